<?xml version="1.0"?>
<!--
  Elbow flexion/extension + forearm pronation/supination, one IMU on the dorsal wrist:
  the biomechanical model of El-Gohary & McNames, "Human joint angles tracking with
  inertial sensors" (Fig. 1), written so that Pinocchio reproduces the paper's closed-form
  observation model exactly (limbtrack.analytic checks this to 1e-9).

  Frames (SI units: m, rad):
    world          URDF root, z up; gravity (0, 0, -9.81) m/s^2.
    upper_arm      the paper's fixed frame {X0, Y0, Z0}: X0 forward (horizontal), Y0 up,
                   Z0 = elbow flexion axis Z1 (pointing to the subject's right for a left arm).
    forearm        Z2 = pronation axis, along the forearm from elbow to wrist.
    wrist_imu      the sensor's axes: x, y across the wrist, z along the forearm, at l_f
                   from the elbow on the pronation axis.
  Angles follow the paper: elbow_flexion = 0 with the forearm horizontal and pointing
  forward, positive raising the hand (anatomical flexion minus 90 deg when the upper arm
  hangs vertically); forearm_pronation = 0 at the sensor's nominal orientation.

  Forearm length l_f = 0.2555 m: Winter, "Biomechanics and Motor Control of Human
  Movement" (4th ed., 2009), Table 4.1, forearm = 0.146 x height, for a 1.75 m subject.
  Limits: elbow 0..145 deg anatomical flexion with the upper arm vertical (-90..55 deg here),
  forearm +-85 deg (normal range of motion, AAOS).
-->
<robot name="elbow_forearm">
  <link name="world"/>
  <joint name="upper_arm_fixed" type="fixed">
    <parent link="world"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="upper_arm"/>
  <joint name="elbow_flexion" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm_proximal"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5708" upper="0.9599" effort="50" velocity="20"/>
  </joint>
  <link name="forearm_proximal"/>
  <joint name="forearm_pronation" type="revolute">
    <parent link="forearm_proximal"/>
    <child link="forearm"/>
    <!-- maps Y2 onto Z1 and Z2 onto X1: the forearm lies along X1 -->
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.4835" upper="1.4835" effort="20" velocity="20"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0 0 0.1097" rpy="0 0 0"/>
      <mass value="1.12"/>
      <inertia ixx="0.0066" ixy="0" ixz="0" iyy="0.0066" iyz="0" izz="0.0012"/>
    </inertial>
  </link>
  <joint name="wrist_imu_fixed" type="fixed">
    <parent link="forearm"/>
    <child link="wrist_imu"/>
    <origin xyz="0 0 0.2555" rpy="0 0 0"/>
  </joint>
  <link name="wrist_imu"/>
</robot>
