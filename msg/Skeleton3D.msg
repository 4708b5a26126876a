# One person's 3D skeleton, stamped with the input images' stamp, in header.frame_id (the world frame).
std_msgs/Header header
# REP-155 style body id (5 characters); frames are body_<id>, l_wrist_<id>, ...
string body_id
# H36M 17 joint names, in the order of the arrays below.
string[] joint_names
# Joint positions in metres.
geometry_msgs/Point[] positions
# Mean confidence of the views used; 0 for a joint that could not be triangulated.
float32[] confidence
# Number of views used per joint (0 = not triangulated).
uint8[] num_views
# Mean reprojection error per joint, pixels.
float32[] reprojection_error
# Root (pelvis, hip midpoint) position, metres.
geometry_msgs/Point root
# Per-joint status (with the temporal filter, ~filter): MEASURED positions are filtered
# triangulations of this instant, PREDICTED ones bridge a short gap (joint not triangulated or
# rejected as an outlier, for up to ~filter_max_prediction s), MISSING joints have no position.
# Without the filter: MEASURED when triangulated, else MISSING.
uint8 MISSING=0
uint8 MEASURED=1
uint8 PREDICTED=2
uint8[] status
