# One tap's observation: the marker displacement averaged over the frames taken
# at depth (5 by default), as the paper's models consume it. Tracker -> predictor on /tactip/tap.

std_msgs/Header header        # stamp: capture time of the last averaged frame
uint32 tap_id                 # the robot tap this observation belongs to (from TapEvent)
uint16 n_markers              # markers in the reference set (127 -> 254 displacement values)
uint16 n_tracked              # markers tracked in every averaged frame
uint16 frames_averaged        # frames that went into the average
float32[] displacement        # x0,y0,x1,y1,... mean displacement in pixels, length 2*n_markers
geometry_msgs/Pose sensor_pose  # sensor pose in the work frame at the tap (metres, quaternion); all-zero position and identity orientation when unknown
uint16 n_filled               # markers tracked in none of the averaged frames: their values come from the lost-marker rule (tactile_common.lost_markers: the mean of their reference neighbours' displacement)
bool[] filled                 # filled[i] true where marker i's value is filled; length n_markers (empty from a producer that predates the field)
