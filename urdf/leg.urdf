<?xml version="1.0"?>
<!--
  A right human leg for IMU joint-angle tracking: hip (3 DoF), knee flexion, ankle
  dorsiflexion and subtalar inversion, with three IMU sites. Kinematics only: no inertial,
  visual or collision elements (Pinocchio and yourdfpy load it without meshes).

  Segment lengths: Winter, "Biomechanics and Motor Control of Human Movement" (4th ed.,
  2009), segment lengths as fractions of body height H (Fig. 4.1, used with Table 4.1),
  for a subject of H = 1.75 m:
    thigh        0.245 H = 0.42875 m  hip centre -> knee axis
    shank        0.246 H = 0.4305 m   knee axis -> ankle axis
    foot height  0.039 H = 0.06825 m  ankle axis -> sole (frames heel and toe lie on the sole)
    foot length  0.152 H = 0.266 m    heel -> toe tip
  The ankle sits 0.0665 m (a quarter of the foot length) in front of the heel: an
  assumption, Winter gives no fore-aft position of the ankle.
  limbtrack.scaling.scale_urdf rescales them to another subject (height or measured lengths).

  Frames (SI units: m, rad). At the zero pose every link frame is parallel to pelvis.
    pelvis       URDF root, fixed to the pelvis, origin at the right hip joint centre:
                 x anterior (forward), y to the subject's left, z up.
                 Gravity (0, 0, -9.81) m/s^2.
    thigh        origin at the hip centre; z along the femur from the knee to the hip.
    shank        origin at the knee axis; z along the tibia from the ankle to the knee.
    talus        origin at the ankle centre (between the two ankle joints).
    foot         origin at the ankle centre; x toward the toes, z up at the zero pose.
    heel, toe    points of the sole under the heel and at the tip of the longest toe.
  IMU frames (fixed-joint child links; their axes are the sensor axes):
    thigh_imu    lateral thigh, mid-segment (0.2144 m below the hip centre), 0.075 m
                 lateral of the femoral axis (skin surface). x up (proximal), y posterior,
                 z lateral (outward normal).
    shank_imu    anterior shank on the flat surface of the tibia, 0.18 m below the knee
                 axis, 0.03 m anterior of the tibial axis. x up, y lateral (to the right),
                 z anterior (outward normal).
    foot_imu     dorsum of the midfoot, 0.07 m in front of and 0.01 m below the ankle
                 centre. x toward the toes, y to the left, z up (outward normal).
    pelvis_imu   on the sacrum, 0.12 m behind, 0.09 m medial of and 0.05 m above the hip
                 centre. x up, z backward (outward normal), y to the left. With a moving
                 pelvis (Limb(..., base="floating"), or base floating on the command line) the pelvis is the
                 floating root and this IMU sees it.
  At rest in the zero pose the accelerometers read +9.81 m/s^2 on x (thigh_imu, shank_imu)
  and on z (foot_imu).

  Zero pose: upright standing, knee extended, foot flat with the sole horizontal and the
  toes pointing forward.

  Joints and sign conventions (anatomical; positive as named):
    hip_flexion          about the pelvis lateral axis (-y); + swings the thigh forward.
    hip_adduction        about the anterior-posterior axis (+x after flexion); + moves the
                         thigh toward the midline, - abduction.
    hip_rotation         about the femur long axis (thigh z); + internal rotation (toes turn
                         inward), - external.
        The three hip axes intersect at the hip centre and form the Cardan sequence
        flexion -> adduction -> rotation (the clinical hip convention), singular at
        adduction +-90 deg, far outside the range of motion.
    knee_flexion         about the knee's medial-lateral axis (+y); + bends the knee (foot
                         moves backward); 0 = fully extended.
    ankle_dorsiflexion   talocrural joint, about the medial-lateral axis (-y); + lifts the
                         toes, - plantarflexion.
    ankle_inversion      subtalar joint, simplified to the foot's long axis (+x); + turns
                         the sole toward the midline (inversion), - eversion.

  Limits: normal active range of motion (AAOS, Greene & Heckman 1994), rounded:
    hip flexion -30..120 deg, adduction -45 (abduction)..30 deg, rotation +-45 deg,
    knee 0..135 deg, ankle dorsiflexion -50 (plantar)..20 deg, inversion -15..35 deg.
  effort and velocity are placeholders required by the URDF format.

  Simplifications: no valgus angle at the knee, the knee is a hinge, the ankle axes are
  orthogonal and intersect at the ankle centre (the real subtalar axis is oblique, about
  42 deg up and 23 deg medial from the foot's long axis, and lies below the talocrural axis).
  A left leg is the mirror image (negate y in every origin and flip the signs of the
  adduction, rotation and inversion axes).
-->
<robot name="leg">
  <link name="pelvis"/>
  <joint name="pelvis_imu_fixed" type="fixed">
    <parent link="pelvis"/>
    <child link="pelvis_imu"/>
    <origin xyz="-0.12 0.09 0.05" rpy="0 -1.5707963267948966 0"/>
  </joint>
  <link name="pelvis_imu"/>

  <!-- hip: three intersecting axes at the hip joint centre -->
  <joint name="hip_flexion" type="revolute">
    <parent link="pelvis"/>
    <child link="femur_flexion"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.5236" upper="2.0944" effort="200" velocity="20"/>
  </joint>
  <link name="femur_flexion"/>
  <joint name="hip_adduction" type="revolute">
    <parent link="femur_flexion"/>
    <child link="femur_adduction"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.7854" upper="0.5236" effort="200" velocity="20"/>
  </joint>
  <link name="femur_adduction"/>
  <joint name="hip_rotation" type="revolute">
    <parent link="femur_adduction"/>
    <child link="thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7854" upper="0.7854" effort="200" velocity="20"/>
  </joint>
  <link name="thigh"/>
  <joint name="thigh_imu_fixed" type="fixed">
    <parent link="thigh"/>
    <child link="thigh_imu"/>
    <!-- x up, y posterior, z lateral (-y) -->
    <origin xyz="0 -0.075 -0.2144" rpy="1.5707963267948966 -1.5707963267948966 0"/>
  </joint>
  <link name="thigh_imu"/>

  <!-- knee: thigh 0.245 H -->
  <joint name="knee_flexion" type="revolute">
    <parent link="thigh"/>
    <child link="shank"/>
    <origin xyz="0 0 -0.42875" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="2.3562" effort="200" velocity="20"/>
  </joint>
  <link name="shank"/>
  <joint name="shank_imu_fixed" type="fixed">
    <parent link="shank"/>
    <child link="shank_imu"/>
    <!-- x up, y lateral (-y), z anterior (+x) -->
    <origin xyz="0.03 0 -0.18" rpy="3.141592653589793 -1.5707963267948966 0"/>
  </joint>
  <link name="shank_imu"/>

  <!-- ankle: shank 0.246 H -->
  <joint name="ankle_dorsiflexion" type="revolute">
    <parent link="shank"/>
    <child link="talus"/>
    <origin xyz="0 0 -0.4305" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.8727" upper="0.3491" effort="100" velocity="20"/>
  </joint>
  <link name="talus"/>
  <joint name="ankle_inversion" type="revolute">
    <parent link="talus"/>
    <child link="foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.2618" upper="0.6109" effort="100" velocity="20"/>
  </joint>
  <link name="foot"/>
  <joint name="foot_imu_fixed" type="fixed">
    <parent link="foot"/>
    <child link="foot_imu"/>
    <!-- x toward the toes, y left, z up -->
    <origin xyz="0.07 0 -0.01" rpy="0 0 0"/>
  </joint>
  <link name="foot_imu"/>

  <!-- foot: height 0.039 H below the ankle, length 0.152 H heel to toe -->
  <joint name="heel_fixed" type="fixed">
    <parent link="foot"/>
    <child link="heel"/>
    <origin xyz="-0.0665 0 -0.06825" rpy="0 0 0"/>
  </joint>
  <link name="heel"/>
  <joint name="toe_fixed" type="fixed">
    <parent link="foot"/>
    <child link="toe"/>
    <origin xyz="0.1995 0 -0.06825" rpy="0 0 0"/>
  </joint>
  <link name="toe"/>
</robot>
