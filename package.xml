<?xml version="1.0"?>
<package format="3">
  <name>dh_vlm</name>
  <version>0.1.0</version>
  <description>
    DH-VLM: dual-horizon vehicle-infrastructure cooperative driving. A roadside unit with a
    large vision-language model sends compact latent guidance over V2X to a vehicle with a
    small one, which plans its own 5 s trajectory with it. Today: ROS-free core libraries
    (DAIR-V2X / V2X-Seq-SPD readers and writer, a synthetic cooperative-scenario generator,
    a byte-level BPE tokenizer and trainer, a Qwen2 transformer engine on libtorch), a
    DAIR-V2X-to-rosbag converter with an rviz playback launch, and command-line tools.
    The perception front end, the DH-VLM model, training and the cooperative nodelets are
    being built on top.
  </description>
  <maintainer email="dev@dh-vlm.invalid">dh_vlm developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>catkin</buildtool_depend>

  <depend>roscpp</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>tf2</depend>
  <depend>tf2_ros</depend>
  <depend>tf2_eigen</depend>
  <depend>message_filters</depend>
  <depend>nodelet</depend>
  <depend>pluginlib</depend>
  <depend>roslib</depend>
  <depend>topic_tools</depend>
  <depend>dynamic_reconfigure</depend>
  <depend>diagnostic_updater</depend>
  <depend>diagnostic_msgs</depend>
  <depend>rosbag</depend>
  <depend>cv_bridge</depend>
  <depend>eigen</depend>
  <depend>libpcl-all-dev</depend>
  <depend>libopencv-dev</depend>
  <depend>nlohmann-json-dev</depend>
  <depend>libpcre2-dev</depend>
  <depend>libicu-dev</depend>
  <depend>yaml-cpp</depend>
  <depend>libcli11-dev</depend>
  <depend>libssl-dev</depend>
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
    <!-- dh_vlm/Perception, dh_vlm/QueryFusion, dh_vlm/V2xChannel (lib/libdh_vlm_nodelets.so). -->
    <nodelet plugin="${prefix}/nodelet_plugins.xml"/>
  </export>

</package>
