"""lt_core: Learnable Triangulation of Human Pose (Iskakov et al., ICCV 2019) without ROS.

Submodules are imported on use (``import lt_core.geometry``) so that light users, such as the
stream synchroniser inside a ROS node's import path, do not pay for torch at import time.
"""

__version__ = "0.1.0"
