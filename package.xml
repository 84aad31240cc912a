<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hydroarm</name>
  <version>0.1.0</version>
  <description>
    Anti-saturation flow optimisation for a redundant 7-DOF hydraulic manipulator fed by one pump
    (Cheng, Li, Ding, Xu, Actuators 2021): model, redundancy resolution, planner, PID/valve control,
    a simulated pump-and-cylinder plant, a UDP hardware bridge and MCAP bag tools.
  </description>
  <maintainer email="hydroarm@example.com">hydroarm developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every runtime dependency. ROS packages first, then Python libraries by their rosdep keys
       (checked against ros/rosdistro rosdep/python.yaml and jazzy/distribution.yaml). The pip
       distribution names and pins are in requirements.txt and setup.py install_requires;
       test/test_package_metadata.py checks that the three lists agree. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>  <!-- hardware_bridge is a lifecycle node -->
  <exec_depend>ros2launch</exec_depend>  <!-- `ros2 launch hydroarm *.launch.xml` -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>pinocchio</exec_depend>  <!-- pip: pin -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>  <!-- pip: PyYAML -->
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>  <!-- rosdep: Debian/Ubuntu only -->
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>  <!-- pip: rosbags -->
  <exec_depend>casadi-pip</exec_depend>  <!-- pip: casadi -->
  <!-- pip only (no rosdep key in rosdistro): mcap, daqp, qpsolvers, piqp. Install them with
       `pip install -r requirements.txt` (or `pip install .`), as for a PyPI-only setup. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
