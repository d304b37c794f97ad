<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>shmtf</name>
  <!-- the version is VERSION's (tests/test_packaging.py holds them equal) -->
  <version>0.2.0</version>
  <description>
    A shared-memory transform cache: one tf writer per host (shmtf_writer) stores /tf and
    /tf_static in a POSIX shared-memory segment, and every node answers tf2 lookups from it
    with tf2's exact rules, without a TransformListener: from Python (shmtf.Buffer), C (shmtf.h)
    and C++ (shmtf/buffer.hpp, shmtf::Buffer).
  </description>
  <maintainer email="shmtf@example.com">shmtf maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>python3-numpy</buildtool_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>launch_xml</exec_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
