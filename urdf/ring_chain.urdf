<?xml version="1.0"?>
<!--
  The five-segment mechanical chain of the RING experiments (Bachhuber et al.; the
  authors' x_xy model data/xmls/arm.xml of anonymous-sup-material/ring_supplementary_material),
  written as a URDF for limbtrack: a free-moving first segment, a ball joint, three hinges.

  Frames (SI units: m, rad), z up in the world; gravity (0, 0, -9.81) m/s^2:
    seg1 .. seg5   box segments 0.2 m long along their own x axis, each starting at the
                   joint that carries it.
    imu1 .. imu5   one IMU per segment at the nominal pos="0.1 0 0.035" of arm.xml (the
                   recordings allow +-0.05 m), axes those of the segment (the optical
                   orientations of the data set are already expressed in the IMU axes).
  Joints:
    seg1_free      floating root: seg1's orientation in the world and its linear
                   acceleration (its position is not observable from IMUs).
    seg2_ball      ball joint (x_xy "spherical") at x = 0.2 m on seg1. URDF has no ball
                   joint: type="ball" is limbtrack's reading of it (Pinocchio spherical).
    seg3_rx        hinge about seg3's x axis (along the segment: a twist), at x = 0.2 on seg2.
    seg4_ry        hinge about seg4's y axis, at x = 0.2 on seg3.
    seg5_rz        hinge about seg5's z axis, at x = 0.2 on seg4.
  The hinges are continuous (no limits): the recordings reach about 114, 89 and 94 deg.
  Masses and inertias are the boxes of arm.xml (kinematics do not use them).
-->
<robot name="ring_chain">
  <link name="world"/>
  <joint name="seg1_free" type="floating">
    <parent link="world"/>
    <child link="seg1"/>
  </joint>
  <link name="seg1">
    <inertial>
      <origin xyz="0.1 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0035" iyz="0" izz="0.0035"/>
    </inertial>
    <visual><origin xyz="0.1 0 0"/><geometry><box size="0.2 0.05 0.05"/></geometry></visual>
  </link>
  <joint name="imu1_fixed" type="fixed">
    <parent link="seg1"/><child link="imu1"/><origin xyz="0.1 0 0.035"/>
  </joint>
  <link name="imu1"/>

  <joint name="seg2_ball" type="ball">
    <parent link="seg1"/>
    <child link="seg2"/>
    <origin xyz="0.2 0 0"/>
  </joint>
  <link name="seg2">
    <inertial>
      <origin xyz="0.1 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0035" iyz="0" izz="0.0035"/>
    </inertial>
    <visual><origin xyz="0.1 0 0"/><geometry><box size="0.2 0.05 0.05"/></geometry></visual>
  </link>
  <joint name="imu2_fixed" type="fixed">
    <parent link="seg2"/><child link="imu2"/><origin xyz="0.1 0 0.035"/>
  </joint>
  <link name="imu2"/>

  <joint name="seg3_rx" type="continuous">
    <parent link="seg2"/>
    <child link="seg3"/>
    <origin xyz="0.2 0 0"/>
    <axis xyz="1 0 0"/>
  </joint>
  <link name="seg3">
    <inertial>
      <origin xyz="0.1 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0035" iyz="0" izz="0.0035"/>
    </inertial>
    <visual><origin xyz="0.1 0 0"/><geometry><box size="0.2 0.05 0.05"/></geometry></visual>
  </link>
  <joint name="imu3_fixed" type="fixed">
    <parent link="seg3"/><child link="imu3"/><origin xyz="0.1 0 0.035"/>
  </joint>
  <link name="imu3"/>

  <joint name="seg4_ry" type="continuous">
    <parent link="seg3"/>
    <child link="seg4"/>
    <origin xyz="0.2 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="seg4">
    <inertial>
      <origin xyz="0.1 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0035" iyz="0" izz="0.0035"/>
    </inertial>
    <visual><origin xyz="0.1 0 0"/><geometry><box size="0.2 0.05 0.05"/></geometry></visual>
  </link>
  <joint name="imu4_fixed" type="fixed">
    <parent link="seg4"/><child link="imu4"/><origin xyz="0.1 0 0.035"/>
  </joint>
  <link name="imu4"/>

  <joint name="seg5_rz" type="continuous">
    <parent link="seg4"/>
    <child link="seg5"/>
    <origin xyz="0.2 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="seg5">
    <inertial>
      <origin xyz="0.1 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0035" iyz="0" izz="0.0035"/>
    </inertial>
    <visual><origin xyz="0.1 0 0"/><geometry><box size="0.2 0.05 0.05"/></geometry></visual>
  </link>
  <joint name="imu5_fixed" type="fixed">
    <parent link="seg5"/><child link="imu5"/><origin xyz="0.1 0 0.035"/>
  </joint>
  <link name="imu5"/>
</robot>
