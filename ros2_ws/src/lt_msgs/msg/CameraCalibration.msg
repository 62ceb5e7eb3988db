# Intrinsics and pose of one camera of a rig.

string name                          # camera name (matches the image topic's camera)
sensor_msgs/CameraInfo info          # intrinsics and distortion (info.header.frame_id = optical frame)
# Pose of the camera's optical frame (REP-103 optical: x right, y down, z forward) in the rig
# message's header.frame_id, in metres. A world point X maps to camera coordinates as
# x_cam = R^T (X - position), with R the rotation of `pose`.
geometry_msgs/Pose pose
