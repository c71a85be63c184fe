<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>moirl_ros</name>
  <version>0.1.0</version>
  <description>Online cost learning with MO-IRL: learn the weights of an interpretable
    optimal-control cost from demonstrations and act on it with MPC.</description>
  <maintainer email="dev@moirl-ros.invalid">moirl_ros developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <depend>rclpy</depend>
  <depend>moirl_msgs</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>shape_msgs</depend>
  <depend>trajectory_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>diagnostic_msgs</depend>
  <depend>rcl_interfaces</depend>
  <depend>rosgraph_msgs</depend>
  <depend>visualization_msgs</depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- the launch files of launch/ (ros2 launch moirl_ros ...) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>crocoddyl</exec_depend>
  <!-- teach_ui's page (pip: viser; no rosdep key yet) -->
  <exec_depend>python3-trimesh</exec_depend>
  <!-- moirl demo and the tests reserve their ROS_DOMAIN_ID by its port convention -->
  <exec_depend>domain_coordinator</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- the page's tests drive Debian's chromium with Playwright (pip) -->
  <test_depend>chromium</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
