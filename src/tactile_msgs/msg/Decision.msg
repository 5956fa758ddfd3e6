# The sequential-decision node's verdict after one or more taps, on /tactip/decision.

std_msgs/Header header        # stamp: when the decision was made
uint32[] tap_ids              # the taps the decision considered, oldest first
QuantityEstimate[] estimates  # the accepted (or best so far) estimate of each quantity
bool accepted                 # true when uncertainty fell below the threshold; false asks for a re-tap
string reason                 # why: e.g. "entropy 1.9 > 1.2 nats on position; re-tapping"
