<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexarm</name>
  <version>0.1.0</version>
  <description>Vibration-suppressing trajectory planning for flexible-link arms (via-point quintics
    optimised by PSO offline and a BPNN online), served over ROS 2 and executed on a coupled simulator.</description>
  <maintainer email="flexarm@example.com">flexarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every module the code imports at run time, as rosdep keys (README "Using it from a
       full ROS 2 install"; test/test_packaging.py checks the imports against this list).
       dask[distributed] (only for the scheduler option of flexarm train database) has no
       rosdep key: pip install "dask[distributed]==2026.11.0" -->
  <depend>flexarm_interfaces</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
