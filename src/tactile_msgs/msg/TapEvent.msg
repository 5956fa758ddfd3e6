# A phase change of one robot tap, published by abb_rapid_bridge on /robot/tap_event.
# The marker tracker averages the frames that follow AT_DEPTH into one TapObservation.

uint8 STARTED=0     # the tap goal was accepted and the approach motion began
uint8 AT_DEPTH=1    # the sensor is pressed to the commanded depth and dwells: frames now count
uint8 DONE=2        # the sensor retracted; the tap finished normally
uint8 FAILED=3      # the tap was refused, cancelled or the controller failed; see message

std_msgs/Header header   # stamp: when the phase was reached; frame_id: the robot work frame
uint32 tap_id            # identifies the tap across TapEvent, TapObservation, TactilePrediction, Decision
uint8 phase              # one of the constants above
string message           # human-readable detail, empty when nothing to add
