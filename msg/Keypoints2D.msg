# 2D joints of one camera view, stamped with the input image's header.
std_msgs/Header header
string camera_name
uint32 image_width
uint32 image_height
# H36M 17 joint names, in the order of the arrays below.
string[] joint_names
# Pixel positions in the original (distorted) image.
float32[] x
float32[] y
# Raw heatmap peak per joint; valid[i] is false when the peak was not positive.
float32[] confidence
bool[] valid
# Square crop the network saw, in original-image pixels.
sensor_msgs/RegionOfInterest crop
