<?xml version="1.0"?>
<package format="3">
  <name>dh_vlm</name>
  <version>0.1.0</version>
  <description>
    DH-VLM: dual-horizon vehicle-infrastructure cooperative driving. A roadside unit with a
    large vision-language model sends compact latent guidance over V2X to a vehicle with a
    small one, which plans its own 5 s trajectory with it. ROS-free core library (data,
    geometry, transformer engine, planning, metrics), ROS nodelets and command-line tools.
  </description>
  <maintainer email="dev@dh-vlm.invalid">dh_vlm developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>catkin</buildtool_depend>

  <depend>roscpp</depend>
  <depend>nodelet</depend>
  <depend>pluginlib</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>tf2</depend>
  <depend>tf2_ros</depend>
  <depend>tf2_eigen</depend>
  <depend>tf2_geometry_msgs</depend>
  <depend>rosbag</depend>
  <depend>cv_bridge</depend>
  <depend>pcl_conversions</depend>
  <depend>message_filters</depend>
  <depend>eigen</depend>
  <depend>libpcl-all-dev</depend>
  <depend>libopencv-dev</depend>
  <depend>nlohmann-json-dev</depend>
  <depend>libpcre2-dev</depend>
  <depend>libicu-dev</depend>
  <depend>yaml-cpp</depend>
  <!-- libtorch (Debian libtorch-dev) has no rosdep key; scripts/setup.sh installs it. -->

  <build_depend>message_generation</build_depend>
  <build_export_depend>message_runtime</build_export_depend>
  <exec_depend>message_runtime</exec_depend>
  <exec_depend>rviz</exec_depend>
  <exec_depend>roslaunch</exec_depend>

  <test_depend>rostest</test_depend>
  <test_depend>roslaunch</test_depend>
  <test_depend>gtest</test_depend>

  <export>
    <nodelet plugin="${prefix}/nodelet_plugins.xml"/>
  </export>
</package>
