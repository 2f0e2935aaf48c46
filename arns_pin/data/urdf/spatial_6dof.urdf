<?xml version="1.0"?>
<!--
  A spatial 6-joint arm on a free-floating base, for testing: off-axis joints (not aligned with any
  frame axis), rotated joint origins, a continuous joint (nq != nv in Pinocchio), a prismatic joint,
  and full inertia tensors with products of inertia. Every inertia is R diag(I) R^T of a homogeneous
  box, so it is physically valid. SI units.
-->
<robot name="spatial_6dof">
  <link name="base_link">
    <inertial>
      <origin xyz="0.02 -0.01 0.03" rpy="0.1 -0.2 0.3"/>
      <mass value="80.0"/>
      <inertia ixx="13.613401" ixy="0.411365" ixz="0.091827" iyy="14.142911" iyz="0.952829" izz="12.510354"/>
    </inertial>
    <visual><geometry><box size="1.0 0.9 1.1"/></geometry><material name="gold"><color rgba="0.85 0.7 0.25 1"/></material></visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0.3 0.1 0.4" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="50" velocity="2"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.1366 0.0191 -0.0090" rpy="-0.0321 -0.1970 -0.2216"/>
      <mass value="2.500"/>
      <inertia ixx="0.016800" ixy="-0.006003" ixz="0.008393" iyy="0.020938" iyz="0.005152" izz="0.018311"/>
    </inertial>
    <visual><origin xyz="0.1366 0.0191 -0.0090"/><geometry><box size="0.331 0.098 0.123"/></geometry><material name="blue"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.05 0.12 0.25" rpy="0.4 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.9" upper="2.9" effort="50" velocity="2"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.1604 0.0173 -0.0095" rpy="-0.3398 0.1125 -0.4561"/>
      <mass value="2.200"/>
      <inertia ixx="0.016418" ixy="0.002679" ixz="0.006142" iyy="0.018467" iyz="-0.003778" izz="0.008737"/>
    </inertial>
    <visual><origin xyz="0.1604 0.0173 -0.0095"/><geometry><box size="0.313 0.089 0.115"/></geometry><material name="blue"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.45 -0.05 0.02" rpy="0 0.2 -0.1"/>
    <axis xyz="0.48 0.6 0.64"/>
    <limit lower="-2.9" upper="2.9" effort="50" velocity="2"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.1419 0.0199 -0.0101" rpy="-0.3076 0.1920 -0.2994"/>
      <mass value="1.900"/>
      <inertia ixx="0.013269" ixy="0.004748" ixz="-0.002935" iyy="0.009449" iyz="0.004334" izz="0.012818"/>
    </inertial>
    <visual><origin xyz="0.1419 0.0199 -0.0101"/><geometry><box size="0.302 0.090 0.114"/></geometry><material name="blue"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="joint4" type="continuous">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.38 0.04 -0.03" rpy="0.1 0 0"/>
    <axis xyz="1 0 0"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.1412 0.0198 -0.0101" rpy="0.2418 -0.4085 0.0411"/>
      <mass value="1.600"/>
      <inertia ixx="0.008219" ixy="-0.002103" ixz="0.005404" iyy="0.015004" iyz="0.001570" izz="0.009694"/>
    </inertial>
    <visual><origin xyz="0.1412 0.0198 -0.0101"/><geometry><box size="0.318 0.080 0.125"/></geometry><material name="blue"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="joint5" type="prismatic">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.1 0.0 0.05" rpy="0 0 0.5"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-0.2" upper="0.3" effort="50" velocity="1"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0.1614 0.0176 -0.0101" rpy="-0.1206 0.4787 0.0900"/>
      <mass value="1.300"/>
      <inertia ixx="0.008681" ixy="-0.002931" ixz="-0.003998" iyy="0.010662" iyz="-0.003025" izz="0.008316"/>
    </inertial>
    <visual><origin xyz="0.1614 0.0176 -0.0101"/><geometry><box size="0.325 0.097 0.111"/></geometry><material name="blue"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.12 0.03 0.01" rpy="0 -0.3 0"/>
    <axis xyz="0.267261 0.534522 0.801784"/>
    <limit lower="-2.9" upper="2.9" effort="50" velocity="2"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0.1519 0.0176 -0.0094" rpy="-0.2850 0.1718 -0.1996"/>
      <mass value="1.000"/>
      <inertia ixx="0.008722" ixy="-0.002043" ixz="-0.002290" iyy="0.007596" iyz="-0.003216" izz="0.005706"/>
    </inertial>
    <visual><origin xyz="0.1519 0.0176 -0.0094"/><geometry><box size="0.330 0.093 0.120"/></geometry><material name="blue"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="ee_joint" type="fixed">
    <parent link="link6"/>
    <child link="ee"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ee"/>
</robot>
