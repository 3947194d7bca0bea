<?xml version="1.0"?>
<!--
  generic6: a small generic 6-axis arm for servoscore (a description of our own, no meshes).
  SPDX-License-Identifier: MIT OR Apache-2.0
  Copyright (c) the servoscore authors.

  About 1 kg of arm on a fixed base: base yaw (joint1), shoulder pitch (joint2), elbow pitch
  (joint3), forearm roll (joint4), wrist pitch (joint5), hand roll (joint6), then a fixed
  fingertip link (tool_link). Every joint turns about its own z axis; the frames between are
  turned by the origins' rpy (±π/2 about x), as many industrial descriptions do. At zero the arm
  stands straight up: shoulder 0.15 m above the base, upper arm 0.20 m, forearm 0.20 m (elbow to
  wrist pitch), hand 0.12 m to the fingertip, 0.67 m in all. Links as thin cylinders (their
  inertial frames turned so that z lies along the cylinder). Limits: 6 rad/s, 10 N·m, every
  joint. Units: m, kg, kg·m², rad.

  The chain for servoscore: base_link → tool_link.
-->
<robot name="generic6">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="4.0e-4" ixy="0" ixz="0" iyy="4.0e-4" iyz="0" izz="5.6e-4"/>
    </inertial>
  </link>

  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <mass value="0.20"/>
      <inertia ixx="1.617e-4" ixy="0" ixz="0" iyy="1.617e-4" iyz="0" izz="1.6e-4"/>
    </inertial>
  </link>

  <!-- The upper arm runs along −y of its frame (up, at zero). -->
  <link name="link2">
    <inertial>
      <origin xyz="0 -0.10 0" rpy="1.5707963267948966 0 0"/>
      <mass value="0.30"/>
      <inertia ixx="1.0675e-3" ixy="0" ixz="0" iyy="1.0675e-3" iyz="0" izz="1.35e-4"/>
    </inertial>
  </link>

  <link name="link3">
    <inertial>
      <origin xyz="0 -0.045 0" rpy="1.5707963267948966 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="1.35e-4" ixy="0" ixz="0" iyy="1.35e-4" iyz="0" izz="6.75e-5"/>
    </inertial>
  </link>

  <link name="link4">
    <inertial>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="1.85e-4" ixy="0" ixz="0" iyy="1.85e-4" iyz="0" izz="6.75e-5"/>
    </inertial>
  </link>

  <link name="link5">
    <inertial>
      <origin xyz="0 -0.04 0" rpy="1.5707963267948966 0 0"/>
      <mass value="0.10"/>
      <inertia ixx="6.896e-5" ixy="0" ixz="0" iyy="6.896e-5" iyz="0" izz="3.125e-5"/>
    </inertial>
  </link>

  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.167e-5" ixy="0" ixz="0" iyy="1.167e-5" iyz="0" izz="1.0e-5"/>
    </inertial>
  </link>

  <!-- The fingertip: a small pad at the end of the hand. -->
  <link name="tool_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1.0e-7" ixy="0" ixz="0" iyy="1.0e-7" iyz="0" izz="1.0e-7"/>
    </inertial>
  </link>

  <joint name="joint1" type="revolute">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="6.0" effort="10.0"/>
  </joint>

  <!-- Shoulder pitch: its z is the base's +y at zero; its −y points up. -->
  <joint name="joint2" type="revolute">
    <origin xyz="0 0 0.07" rpy="-1.5707963267948966 0 0"/>
    <parent link="link1"/>
    <child link="link2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.8" upper="1.8" velocity="6.0" effort="10.0"/>
  </joint>

  <joint name="joint3" type="revolute">
    <origin xyz="0 -0.20 0" rpy="0 0 0"/>
    <parent link="link2"/>
    <child link="link3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" velocity="6.0" effort="10.0"/>
  </joint>

  <!-- Forearm roll, about the forearm. -->
  <joint name="joint4" type="revolute">
    <origin xyz="0 -0.09 0" rpy="1.5707963267948966 0 0"/>
    <parent link="link3"/>
    <child link="link4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="6.0" effort="10.0"/>
  </joint>

  <joint name="joint5" type="revolute">
    <origin xyz="0 0 0.11" rpy="-1.5707963267948966 0 0"/>
    <parent link="link4"/>
    <child link="link5"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" velocity="6.0" effort="10.0"/>
  </joint>

  <!-- Hand roll, about the hand. -->
  <joint name="joint6" type="revolute">
    <origin xyz="0 -0.08 0" rpy="1.5707963267948966 0 0"/>
    <parent link="link5"/>
    <child link="link6"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="6.0" effort="10.0"/>
  </joint>

  <joint name="tool_joint" type="fixed">
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <parent link="link6"/>
    <child link="tool_link"/>
  </joint>
</robot>
