<?xml version="1.0"?>
<package format="3">
  <name>shmtf_consumer</name>
  <version>0.0.1</version>
  <description>A C++ node's build that uses shmtf through find_package.</description>
  <maintainer email="test@example.com">test</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <depend>shmtf</depend>
  <export><build_type>ament_cmake</build_type></export>
</package>
