<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>emotive_ros</name>
  <version>0.1.0</version>
  <description>EMoTive (ICCV 2025) on ROS 2: dense optical flow, motion in depth and scene flow from an event camera.</description>
  <maintainer email="emotive-ros@users.noreply.github.com">emotive_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every module the node imports is declared here (test/test_ros_install.py checks it).
       rosdep keys: ROS packages by name, Python ones as python3-*. torch and the pip-only
       packages (rosbags, mcap, hdf5plugin: the bag tool only) have no apt package on Jazzy:
       install them into a venv created with system site packages (README "On a ROS 2 install"). -->
  <depend>rclpy</depend>
  <depend>rcl_interfaces</depend>
  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>event_camera_msgs</depend>
  <!-- Legacy event types are optional: the node and the bag tool use them when installed
       (here `make setup` builds all four from msg_adapters/msg_defs). On a ROS install
       where they are released, add them to your workspace:
       event_array_msgs, dvs_msgs, prophesee_event_msgs -->

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <!-- pip only (no rosdep key): torch (python3-torch-pip), onnxruntime, onnx (setting backend: onnxruntime),
       rosbags, mcap, mcap-ros2-support, hdf5plugin -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
