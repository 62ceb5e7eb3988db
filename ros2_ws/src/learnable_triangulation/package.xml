<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>learnable_triangulation</name>
  <version>0.1.0</version>
  <description>Multi-camera 3D human pose for ROS 2: learnable triangulation (Iskakov et al., ICCV 2019) of N synchronised camera streams into a 3D skeleton, with bag conversion and replay tools.</description>
  <maintainer email="maintainers@learnable-triangulation.invalid">Learnable triangulation maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lt_msgs</exec_depend>
  <!-- Used when installed (full ROS installs); the package falls back to its own
       implementation of the same interface otherwise (pip-based ROS has none). -->
  <exec_depend>message_filters</exec_depend>
  <!-- Only for launch/ and rviz/ on a full ROS install. -->
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <!-- lt_core (the ROS-free core library, core/ in this repository) is installed with pip. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
