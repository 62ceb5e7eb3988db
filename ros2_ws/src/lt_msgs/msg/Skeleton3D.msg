# A 3D human skeleton triangulated from several synchronised cameras.
# header.stamp is the stamp of the input images; header.frame_id is the world frame.

std_msgs/Header header
string[] joint_names                 # Human3.6M 17-joint order unless the model says otherwise
geometry_msgs/Point[] positions      # metres, in header.frame_id; same length as joint_names
float32[] confidences                # per joint, 0..1
bool[] valid                         # per joint; positions of invalid joints are NaN
string method                        # "ransac", "algebraic" or "volumetric"
string model                         # model preset name
CameraContribution[] cameras         # one entry per configured camera
builtin_interfaces/Duration latency  # from header.stamp to publication
