# The sequential-decision node's verdict on one episode, on /tactip/decision (one per episode).

# How the episode ended (field `outcome`). `accepted` says whether it ended in an answer;
# `outcome` says which answer.
uint8 OUTCOME_LOCALISED=0  # accepted: `estimates` hold the contact's position and orientation
uint8 OUTCOME_FLAT=1       # accepted: nothing to localise (no ridge under or within reach of
                           # the tip); `estimates` hold no position or orientation (at most
                           # curvature, the evidence for the call)
uint8 OUTCOME_GAVE_UP=2    # not accepted: no answer; `reason` says why, `estimates` are the
                           # best so far (may be empty)

std_msgs/Header header        # stamp: when the decision was made; frame_id "episode" (the start pose)
uint32[] tap_ids              # the taps the decision considered, oldest first
QuantityEstimate[] estimates  # the estimate of each quantity, SI units; each mixture is the
                              # full posterior the decision was made on (all components)
bool accepted                 # true for OUTCOME_LOCALISED and OUTCOME_FLAT, false for OUTCOME_GAVE_UP
uint8 outcome                 # one of the OUTCOME_* constants above
string reason                 # why: e.g. "episode 3 (fused): accepted after 2 tap(s): entropy ..."
