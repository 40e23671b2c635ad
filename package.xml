<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pendulum_ros</name>
  <version>0.1.0</version>
  <description>Identification, swing-up (five laws, hard and soft interception) and balance (LQ with
    integral action and state estimator, double-loop dynamic controller) of a cart-and-pole and a
    rotary pendulum, as a ROS 2 node graph with a simulated and a hardware driver.</description>
  <maintainer email="pendulum-ros@users.noreply.github.com">pendulum_ros developers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- One exec_depend per third-party import of pendulum_ros/ (test/test_conventions.py checks
       both ways). Keys not in ros/rosdistro's rosdep (python3-*-pip) are defined in
       rosdep/pendulum_ros.yaml. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosidl_runtime_py</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- not imported: every process loads the Fast DDS profile in config/ -->
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-control-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <!-- the optimal swing-up law and the live visualizer -->
  <exec_depend>casadi-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
