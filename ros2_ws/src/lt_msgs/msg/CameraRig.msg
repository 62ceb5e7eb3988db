# The calibration of a multi-camera rig, so recordings can carry it.
# header.frame_id is the world frame that the camera poses are given in.

std_msgs/Header header
CameraCalibration[] cameras
