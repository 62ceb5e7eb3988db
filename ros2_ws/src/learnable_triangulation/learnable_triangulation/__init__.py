"""ROS 2 side of learnable triangulation: thin conversions and the node; the logic lives in lt_core."""
