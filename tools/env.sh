# Source this (bash) to use the project's venv and ROS workspace: `source tools/env.sh`.
# With a system ROS install, source /opt/ros/jazzy/setup.bash first and set LT_USE_SYSTEM_ROS=1.
_lt_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export VIRTUAL_ENV=$_lt_root/.venv
export PATH=$VIRTUAL_ENV/bin:$PATH
if [ "${LT_USE_SYSTEM_ROS:-0}" != 1 ]; then
  # The pip-installed ROS lives in the venv, which is an ament prefix nobody else announces.
  export AMENT_PREFIX_PATH=$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}
fi
# Generated type-support libraries have no RPATH: the workspace setup adds them to the paths.
if [ -f "$_lt_root/ros2_ws/install/setup.bash" ]; then
  # shellcheck disable=SC1091
  source "$_lt_root/ros2_ws/install/setup.bash"
fi
# Lossless multi-camera images over shared memory (see config/fastdds_profile.xml).
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$_lt_root/config/fastdds_profile.xml}
# ... with its reader memory policy (bounded memory under varied image sizes), which rmw_fastrtps
# applies only when told to.
export RMW_FASTRTPS_USE_QOS_FROM_XML=${RMW_FASTRTPS_USE_QOS_FROM_XML:-1}
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
unset _lt_root
