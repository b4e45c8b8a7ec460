<?xml version="1.0"?>
<package format="2">
  <name>drake_grasp</name>
  <version>0.1.0</version>
  <description>Models of drake_grasp: Niryo One arm, parallel-jaw gripper, table, ArUco plate, YCB-like objects.</description>
  <maintainer email="drake_grasp@example.org">drake_grasp</maintainer>
  <license>BSD-3-Clause</license>
</package>
