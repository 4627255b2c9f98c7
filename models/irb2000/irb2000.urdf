<?xml version="1.0"?>
<!--
  6-DOF anthropomorphic arm with a spherical wrist, modelled on the ABB IRB 2000.
  Dimensions, limits, masses and inertias: see README.md beside this file.
  All link frames are parallel to the base frame B at q = 0 (B = world, z up).
  d1 = 0.75, a2 = 0.71, a3 = 0.125, d4 = 0.85, d6 = 0.10 (metres).
  Closed-form kinematics of this exact geometry: vfdrake/kinematics.py.
  Visual geometry only; no collision geometry on the arm links.
-->
<robot name="irb2000">
  <material name="abb_orange">
    <color rgba="0.95 0.45 0.05 1.0"/>
  </material>
  <material name="dark_grey">
    <color rgba="0.25 0.25 0.27 1.0"/>
  </material>
  <material name="steel">
    <color rgba="0.6 0.6 0.62 1.0"/>
  </material>

  <!-- Base: welded to the world by the station (no joint to world here). -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <mass value="120.0"/>
      <inertia ixx="3.325" ixy="0" ixz="0" iyy="3.325" iyz="0" izz="5.4"/>
    </inertial>
    <visual name="base_plate">
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.30" length="0.25"/></geometry>
      <material name="dark_grey"/>
    </visual>
  </link>

  <!-- Link 1: rotating column and shoulder housing. -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.50" rpy="0 0 0"/>
      <mass value="100.0"/>
      <inertia ixx="3.293" ixy="0" ixz="0" iyy="3.293" iyz="0" izz="2.42"/>
    </inertial>
    <visual name="column">
      <origin xyz="0 0 0.475" rpy="0 0 0"/>
      <geometry><cylinder radius="0.22" length="0.45"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <visual name="shoulder_housing">
      <origin xyz="0 0 0.75" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.16" length="0.40"/></geometry>
      <material name="abb_orange"/>
    </visual>
  </link>

  <!-- Link 2: upper arm, vertical at q = 0 (joint 2 to joint 3, a2 = 0.71). -->
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.355" rpy="0 0 0"/>
      <mass value="60.0"/>
      <inertia ixx="2.618" ixy="0" ixz="0" iyy="2.648" iyz="0" izz="0.226"/>
    </inertial>
    <visual name="upper_arm">
      <origin xyz="0 0 0.355" rpy="0 0 0"/>
      <geometry><box size="0.16 0.14 0.71"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <visual name="elbow_housing">
      <origin xyz="0 0 0.71" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.11" length="0.22"/></geometry>
      <material name="abb_orange"/>
    </visual>
  </link>

  <!-- Link 3: elbow and rear forearm housing (axis-4 motor, counterweight). -->
  <link name="link3">
    <inertial>
      <origin xyz="-0.05 0 0.10" rpy="0 0 0"/>
      <mass value="40.0"/>
      <inertia ixx="0.3417" ixy="0" ixz="0" iyy="0.7417" iyz="0" izz="0.6667"/>
    </inertial>
    <visual name="forearm_housing">
      <origin xyz="-0.05 0 0.10" rpy="0 0 0"/>
      <geometry><box size="0.40 0.20 0.25"/></geometry>
      <material name="abb_orange"/>
    </visual>
  </link>

  <!-- Link 4: forearm tube, rolls about +x through the wrist centre.
       Frame at the wrist centre; slim (radius 0.06 m) so it hides little from cameras. -->
  <link name="link4">
    <inertial>
      <origin xyz="-0.38 0 0" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="0.0216" ixy="0" ixz="0" iyy="0.4204" iyz="0" izz="0.4204"/>
    </inertial>
    <visual name="forearm_tube">
      <origin xyz="-0.38 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.64"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <visual name="wrist_fork_left">
      <origin xyz="-0.04 0.045 0" rpy="0 0 0"/>
      <geometry><box size="0.08 0.015 0.08"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <visual name="wrist_fork_right">
      <origin xyz="-0.04 -0.045 0" rpy="0 0 0"/>
      <geometry><box size="0.08 0.015 0.08"/></geometry>
      <material name="abb_orange"/>
    </visual>
  </link>

  <!-- Link 5: wrist housing, pitches about +y through the wrist centre. -->
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.004375" ixy="0" ixz="0" iyy="0.00375" iyz="0" izz="0.004375"/>
    </inertial>
    <visual name="wrist_housing">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.075"/></geometry>
      <material name="abb_orange"/>
    </visual>
  </link>

  <!-- Link 6: tool rotation disk, rolls about +x through the wrist centre. -->
  <link name="link6">
    <inertial>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0002667" iyz="0" izz="0.0002667"/>
    </inertial>
    <visual name="tool_disk">
      <origin xyz="0.07 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.04"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <!-- Flange: mounting face; frame +z = tool axis (= +x of link6). -->
  <link name="flange">
    <inertial>
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="4.083e-06" ixy="0" ixz="0" iyy="4.083e-06" iyz="0" izz="8e-06"/>
    </inertial>
    <visual name="flange_face">
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.01"/></geometry>
      <material name="dark_grey"/>
    </visual>
  </link>

  <!-- Joints. Angles in rad, velocities in rad/s, efforts in N m. -->
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +/-170 deg, 115 deg/s -->
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.007128639793479" effort="50000"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.75" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- [-90, 110] deg, 115 deg/s -->
    <limit lower="-1.5707963267948966" upper="1.9198621771937625" velocity="2.007128639793479" effort="50000"/>
  </joint>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.71" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- [-110, 90] deg, 115 deg/s -->
    <limit lower="-1.9198621771937625" upper="1.5707963267948966" velocity="2.007128639793479" effort="50000"/>
  </joint>

  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.85 0 0.125" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <!-- +/-180 deg, 280 deg/s -->
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="4.886921905584122" effort="5000"/>
  </joint>

  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- +/-125 deg, 300 deg/s -->
    <limit lower="-2.1816615649929116" upper="2.1816615649929116" velocity="5.235987755982989" effort="5000"/>
  </joint>

  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <!-- +/-270 deg, 400 deg/s -->
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="6.981317007977318" effort="5000"/>
  </joint>

  <!-- Flange frame at wrist centre + (d6, 0, 0), R_link6_flange = RotY(+90 deg). -->
  <joint name="flange_weld" type="fixed">
    <parent link="link6"/>
    <child link="flange"/>
    <origin xyz="0.10 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>

  <!-- One actuator per joint, named like the joint. -->
  <transmission name="joint1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint1"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="joint1"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="joint2_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint2"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="joint2"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="joint3_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint3"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="joint3"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="joint4_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint4"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="joint4"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="joint5_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint5"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="joint5"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="joint6_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint6"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="joint6"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
</robot>
