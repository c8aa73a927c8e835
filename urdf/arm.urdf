<?xml version="1.0"?>
<!--
  A right human arm for IMU joint-angle tracking: shoulder (3 DoF), elbow flexion,
  forearm pronation/supination and wrist (2 DoF), with three IMU sites. Kinematics only:
  no inertial, visual or collision elements (Pinocchio and yourdfpy load it without meshes).

  Segment lengths: Winter, "Biomechanics and Motor Control of Human Movement" (4th ed.,
  2009), segment lengths as fractions of body height H (Fig. 4.1, used with Table 4.1),
  for a subject of H = 1.75 m:
    upper arm  0.186 H = 0.3255 m   glenohumeral centre -> elbow axis
    forearm    0.146 H = 0.2555 m   elbow axis -> wrist axis
    hand       0.108 H = 0.1890 m   wrist axis -> tip of the middle finger (frame fingertip)
  limbtrack.scaling.scale_urdf rescales them to another subject (height or measured lengths).

  Frames (SI units: m, rad). At the zero pose every link frame is parallel to thorax.
    thorax         URDF root, fixed to the trunk, origin at the right glenohumeral (shoulder)
                   centre: x anterior (forward), y to the subject's left, z up.
                   Gravity (0, 0, -9.81) m/s^2.
    upper_arm      origin at the glenohumeral centre; z along the humerus from the elbow to
                   the shoulder (proximal), y to the left (medial), x anterior.
    forearm        origin at the elbow axis; z along the forearm (wrist -> elbow), the
                   pronation axis. (forearm_proximal: between elbow and pronation joints.)
    hand           origin at the wrist centre; z from the fingertip to the wrist.
    fingertip      tip of the middle finger, 0.189 m distal of the wrist.
  IMU frames (fixed-joint child links; their axes are the sensor axes). Every sensor has
  x along the segment pointing proximally (up at the zero pose, so the accelerometer reads
  +9.81 m/s^2 on x at rest), z the outward normal of the skin, y = z x x (posterior at the
  zero pose):
    upper_arm_imu  lateral upper arm, mid-segment (0.1628 m below the shoulder centre),
                   0.045 m lateral of the humeral axis (skin surface).
    wrist_imu      dorsal distal forearm, 0.23 m (0.9 forearm) below the elbow axis,
                   0.025 m dorsal of the pronation axis (lateral at the zero pose).
    hand_imu       dorsum of the hand over the metacarpals, 0.065 m distal of the wrist,
                   0.015 m dorsal.
    trunk_imu      on the upper back over the right scapula, 0.10 m behind, 0.12 m medial
                   of and 0.10 m below the shoulder centre; x up, z backward (the skin
                   normal), y to the left. With a moving trunk (Limb(..., base="floating"), or
                   the command line's base option) the thorax is the floating root and this IMU sees it.

  Zero pose: arm hanging along the body, elbow extended, forearm in neutral rotation
  (thumb forward), palm facing the thigh, wrist straight.

  Joints and sign conventions (anatomical; positive as named):
    shoulder_flexion    about the thorax's lateral axis (-y); + raises the arm forward.
    shoulder_abduction  about the anterior-posterior axis (-x after flexion); + raises the
                        arm sideways, away from the body.
    shoulder_rotation   about the humerus long axis (upper_arm z); + internal rotation
                        (with the elbow at 90 deg, the hand moves toward the belly).
        The three shoulder axes intersect at the glenohumeral centre and form the Cardan
        sequence flexion -> abduction -> rotation, singular (gimbal lock) at abduction
        +-90 deg, where the rotation axis lines up with the flexion axis.
    elbow_flexion       about the elbow's medial-lateral axis (-y); + bends the elbow
                        (hand forward and up); 0 = fully extended.
    forearm_pronation   about the forearm long axis (forearm z); + pronation (the palm turns
                        backward from the zero pose), - supination.
    wrist_flexion       about the wrist's radial-ulnar axis (+x at the zero pose); + palmar
                        flexion (fingers toward the palm side), - extension.
    wrist_deviation     about the wrist's dorsal-palmar axis (+y at the zero pose); + ulnar
                        deviation (fingers toward the little-finger side), - radial.
  The wrist joints are optional for tracking: a Limb without hand_imu does not include them
  by default, and they can be left out of `joints` (locked at the reference pose).

  Limits: normal active range of motion (AAOS, Greene & Heckman 1994):
    shoulder flexion -60..180 deg, abduction -30 (adduction across the front)..180 deg,
    rotation -90 (external)..70 deg, wrist flexion -70..80 deg, deviation -20..30 deg;
    elbow 0..145 deg and forearm +-85 deg as in elbow_forearm.urdf (AAOS: 150, 80/80).
  effort and velocity are placeholders required by the URDF format.

  Simplifications: no carrying angle (the elbow axis is perpendicular to the humerus), the
  pronation axis is the forearm's long axis, the wrist axes intersect at the wrist centre.
  A left arm is the mirror image (negate y in every origin and flip the signs of the
  abduction, rotation, pronation and deviation axes).
-->
<robot name="arm">
  <link name="thorax"/>
  <joint name="trunk_imu_fixed" type="fixed">
    <parent link="thorax"/>
    <child link="trunk_imu"/>
    <origin xyz="-0.10 0.12 -0.10" rpy="0 -1.5707963267948966 0"/>
  </joint>
  <link name="trunk_imu"/>

  <!-- shoulder: three intersecting axes at the glenohumeral centre -->
  <joint name="shoulder_flexion" type="revolute">
    <parent link="thorax"/>
    <child link="humerus_flexion"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.0472" upper="3.1416" effort="100" velocity="20"/>
  </joint>
  <link name="humerus_flexion"/>
  <joint name="shoulder_abduction" type="revolute">
    <parent link="humerus_flexion"/>
    <child link="humerus_abduction"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.5236" upper="3.1416" effort="100" velocity="20"/>
  </joint>
  <link name="humerus_abduction"/>
  <joint name="shoulder_rotation" type="revolute">
    <parent link="humerus_abduction"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5708" upper="1.2217" effort="100" velocity="20"/>
  </joint>
  <link name="upper_arm"/>
  <joint name="upper_arm_imu_fixed" type="fixed">
    <parent link="upper_arm"/>
    <child link="upper_arm_imu"/>
    <!-- x up, y posterior, z lateral (-y) -->
    <origin xyz="0 -0.045 -0.16275" rpy="1.5707963267948966 -1.5707963267948966 0"/>
  </joint>
  <link name="upper_arm_imu"/>

  <!-- elbow: upper arm 0.186 H -->
  <joint name="elbow_flexion" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm_proximal"/>
    <origin xyz="0 0 -0.3255" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="2.5307" effort="50" velocity="20"/>
  </joint>
  <link name="forearm_proximal"/>
  <joint name="forearm_pronation" type="revolute">
    <parent link="forearm_proximal"/>
    <child link="forearm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.4835" upper="1.4835" effort="20" velocity="20"/>
  </joint>
  <link name="forearm"/>
  <joint name="wrist_imu_fixed" type="fixed">
    <parent link="forearm"/>
    <child link="wrist_imu"/>
    <!-- x up, y posterior, z dorsal = lateral (-y) at the zero pose -->
    <origin xyz="0 -0.025 -0.23" rpy="1.5707963267948966 -1.5707963267948966 0"/>
  </joint>
  <link name="wrist_imu"/>

  <!-- wrist: forearm 0.146 H -->
  <joint name="wrist_flexion" type="revolute">
    <parent link="forearm"/>
    <child link="carpus"/>
    <origin xyz="0 0 -0.2555" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.2217" upper="1.3963" effort="10" velocity="20"/>
  </joint>
  <link name="carpus"/>
  <joint name="wrist_deviation" type="revolute">
    <parent link="carpus"/>
    <child link="hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.3491" upper="0.5236" effort="10" velocity="20"/>
  </joint>
  <link name="hand"/>
  <joint name="hand_imu_fixed" type="fixed">
    <parent link="hand"/>
    <child link="hand_imu"/>
    <!-- x up, y posterior, z dorsal = lateral (-y) at the zero pose -->
    <origin xyz="0 -0.015 -0.065" rpy="1.5707963267948966 -1.5707963267948966 0"/>
  </joint>
  <link name="hand_imu"/>

  <!-- hand: 0.108 H, wrist to the tip of the middle finger -->
  <joint name="fingertip_fixed" type="fixed">
    <parent link="hand"/>
    <child link="fingertip"/>
    <origin xyz="0 0 -0.189" rpy="0 0 0"/>
  </joint>
  <link name="fingertip"/>
</robot>
