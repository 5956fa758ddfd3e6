# Marker positions and displacements of one camera frame, in image pixels.
# Published per frame by the marker tracker on /tactip/displacement, and by the
# simulated camera as ground truth on /tactip/sim/markers.

std_msgs/Header header    # stamp: capture time of the source image; frame_id: the camera frame
uint16 n_markers          # number of markers in the reference set (127 for this TacTip)
uint16 n_tracked          # markers matched in this frame (the tracker fills the rest from their neighbours: tactile_common.lost_markers)
float32[] positions       # x0,y0,x1,y1,... marker centres in pixels, length 2*n_markers
float32[] displacement    # positions minus the no-contact reference, pixels, length 2*n_markers
bool[] tracked            # tracked[i] is false where marker i was not seen in this frame
