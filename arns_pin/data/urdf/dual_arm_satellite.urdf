<?xml version="1.0"?>
<!--
  arns-pin: a satellite with two 6-joint arms (the dual-arm robot of the paper's ref. [18], Jiao et
  al.): the "mission" arm on the +y side holds the target, the "balance" arm on the -y side can
  absorb its momentum. Full inertia tensors (R diag(I) R^T of homogeneous boxes, rotated),
  off-axis joint axes, rotated joint origins and joint limits on every joint. SI units.
  Generated once by a script; the numbers are the model.
-->
<robot name="dual_arm_satellite">
  <link name="base_link">
    <inertial>
      <origin xyz="0.0200 -0.0100 0.0300" rpy="0 0 0"/>
      <mass value="400.000"/>
      <inertia ixx="73.821598" ixy="-1.464757" ixz="-0.264103" iyy="88.167830" iyz="0.324515" izz="81.343905"/>
    </inertial>
    <visual><origin xyz="0.0000 0.0000 0.0000"/><geometry><box size="1.200 1.000 1.100"/></geometry><material name="m0.8"><color rgba="0.85 0.7 0.25 1"/></material></visual>
  </link>
  <joint name="mission_joint1" type="revolute">
    <parent link="base_link"/>
    <child link="mission_link1"/>
    <origin xyz="0.300 0.550 0.350" rpy="-0.3000 0.0000 0.1000"/>
    <axis xyz="-0.24638 -0.21225 0.94565"/>
    <limit lower="-2.8" upper="2.8" effort="80" velocity="1.5"/>
  </joint>
  <link name="mission_link1">
    <inertial>
      <origin xyz="0.0750 -0.0062 0.0145" rpy="0 0 0"/>
      <mass value="4.000"/>
      <inertia ixx="0.006380" ixy="-0.001520" ixz="0.001197" iyy="0.009595" iyz="0.000476" izz="0.009825"/>
    </inertial>
    <visual><origin xyz="0.0750 0.0000 0.0000"/><geometry><box size="0.150 0.090 0.090"/></geometry><material name="m0.2"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="mission_joint2" type="revolute">
    <parent link="mission_link1"/>
    <child link="mission_link2"/>
    <origin xyz="0.150 0.000 0.000" rpy="0.1457 0.2587 0.1070"/>
    <axis xyz="-0.05929 0.99513 0.07875"/>
    <limit lower="-2.8" upper="2.8" effort="80" velocity="1.5"/>
  </joint>
  <link name="mission_link2">
    <inertial>
      <origin xyz="0.2250 0.0159 -0.0045" rpy="0 0 0"/>
      <mass value="6.000"/>
      <inertia ixx="0.039073" ixy="0.023635" ixz="-0.039516" iyy="0.096088" iyz="0.014250" izz="0.080787"/>
    </inertial>
    <visual><origin xyz="0.2250 0.0000 0.0000"/><geometry><box size="0.450 0.082 0.082"/></geometry><material name="m0.2"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="mission_joint3" type="revolute">
    <parent link="mission_link2"/>
    <child link="mission_link3"/>
    <origin xyz="0.450 0.000 0.000" rpy="0.0979 -0.0124 -0.0771"/>
    <axis xyz="-0.05197 0.98084 -0.18776"/>
    <limit lower="-2.8" upper="2.8" effort="40" velocity="1.5"/>
  </joint>
  <link name="mission_link3">
    <inertial>
      <origin xyz="0.2000 -0.0077 0.0202" rpy="0 0 0"/>
      <mass value="4.500"/>
      <inertia ixx="0.012502" ixy="0.014582" ixz="-0.014261" iyy="0.057763" iyz="0.004197" izz="0.057949"/>
    </inertial>
    <visual><origin xyz="0.2000 0.0000 0.0000"/><geometry><box size="0.400 0.074 0.074"/></geometry><material name="m0.2"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="mission_joint4" type="revolute">
    <parent link="mission_link3"/>
    <child link="mission_link4"/>
    <origin xyz="0.400 0.000 0.000" rpy="0.1708 -0.2789 0.1621"/>
    <axis xyz="0.98813 -0.06720 0.13812"/>
    <limit lower="-2.0" upper="2.0" effort="15" velocity="1.5"/>
  </joint>
  <link name="mission_link4">
    <inertial>
      <origin xyz="0.0600 -0.0021 -0.0108" rpy="0 0 0"/>
      <mass value="2.000"/>
      <inertia ixx="0.001519" ixy="-0.000181" ixz="0.000275" iyy="0.003106" iyz="0.000031" izz="0.003079"/>
    </inertial>
    <visual><origin xyz="0.0600 0.0000 0.0000"/><geometry><box size="0.120 0.066 0.066"/></geometry><material name="m0.2"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="mission_joint5" type="revolute">
    <parent link="mission_link4"/>
    <child link="mission_link5"/>
    <origin xyz="0.120 0.000 0.000" rpy="0.1803 0.2201 0.1201"/>
    <axis xyz="0.06984 0.97522 0.20993"/>
    <limit lower="-2.8" upper="2.8" effort="10" velocity="1.5"/>
  </joint>
  <link name="mission_link5">
    <inertial>
      <origin xyz="0.0500 0.0189 0.0209" rpy="0 0 0"/>
      <mass value="1.500"/>
      <inertia ixx="0.000921" ixy="-0.000132" ixz="0.000206" iyy="0.001647" iyz="0.000036" izz="0.001614"/>
    </inertial>
    <visual><origin xyz="0.0500 0.0000 0.0000"/><geometry><box size="0.100 0.058 0.058"/></geometry><material name="m0.2"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="mission_joint6" type="revolute">
    <parent link="mission_link5"/>
    <child link="mission_link6"/>
    <origin xyz="0.100 0.000 0.000" rpy="-0.0389 0.0585 -0.2529"/>
    <axis xyz="0.96657 0.11560 -0.22885"/>
    <limit lower="-2.8" upper="2.8" effort="5" velocity="1.5"/>
  </joint>
  <link name="mission_link6">
    <inertial>
      <origin xyz="0.0400 -0.0144 0.0158" rpy="0 0 0"/>
      <mass value="0.800"/>
      <inertia ixx="0.000342" ixy="-0.000028" ixz="-0.000036" iyy="0.000590" iyz="-0.000004" izz="0.000588"/>
    </inertial>
    <visual><origin xyz="0.0400 0.0000 0.0000"/><geometry><box size="0.080 0.050 0.050"/></geometry><material name="m0.2"><color rgba="0.2 0.4 0.8 1"/></material></visual>
  </link>
  <joint name="mission_tool_joint" type="fixed">
    <parent link="mission_link6"/>
    <child link="mission_tool"/>
    <origin xyz="0.080 0 0" rpy="0 0 0"/>
  </joint>
  <link name="mission_tool"/>
  <joint name="balance_joint1" type="revolute">
    <parent link="base_link"/>
    <child link="balance_link1"/>
    <origin xyz="0.300 -0.550 0.350" rpy="0.3000 0.0000 0.1000"/>
    <axis xyz="-0.07642 -0.13820 0.98745"/>
    <limit lower="-2.8" upper="2.8" effort="80" velocity="1.5"/>
  </joint>
  <link name="balance_link1">
    <inertial>
      <origin xyz="0.0750 -0.0043 -0.0058" rpy="0 0 0"/>
      <mass value="4.000"/>
      <inertia ixx="0.006478" ixy="-0.000399" ixz="0.001963" iyy="0.010157" iyz="0.000211" izz="0.009165"/>
    </inertial>
    <visual><origin xyz="0.0750 0.0000 0.0000"/><geometry><box size="0.150 0.090 0.090"/></geometry><material name="m0.3"><color rgba="0.3 0.7 0.4 1"/></material></visual>
  </link>
  <joint name="balance_joint2" type="revolute">
    <parent link="balance_link1"/>
    <child link="balance_link2"/>
    <origin xyz="0.150 0.000 0.000" rpy="0.0704 -0.0359 0.0506"/>
    <axis xyz="0.21299 0.97089 0.10960"/>
    <limit lower="-2.8" upper="2.8" effort="80" velocity="1.5"/>
  </joint>
  <link name="balance_link2">
    <inertial>
      <origin xyz="0.2250 0.0030 -0.0111" rpy="0 0 0"/>
      <mass value="6.000"/>
      <inertia ixx="0.010791" ixy="-0.010414" ixz="0.016526" iyy="0.103456" iyz="0.001834" izz="0.101701"/>
    </inertial>
    <visual><origin xyz="0.2250 0.0000 0.0000"/><geometry><box size="0.450 0.082 0.082"/></geometry><material name="m0.3"><color rgba="0.3 0.7 0.4 1"/></material></visual>
  </link>
  <joint name="balance_joint3" type="revolute">
    <parent link="balance_link2"/>
    <child link="balance_link3"/>
    <origin xyz="0.450 0.000 0.000" rpy="-0.0084 -0.2613 0.0780"/>
    <axis xyz="-0.12903 0.93188 0.33905"/>
    <limit lower="-2.8" upper="2.8" effort="40" velocity="1.5"/>
  </joint>
  <link name="balance_link3">
    <inertial>
      <origin xyz="0.2000 -0.0070 0.0069" rpy="0 0 0"/>
      <mass value="4.500"/>
      <inertia ixx="0.010814" ixy="-0.003594" ixz="0.018186" iyy="0.061801" iyz="0.001276" izz="0.055599"/>
    </inertial>
    <visual><origin xyz="0.2000 0.0000 0.0000"/><geometry><box size="0.400 0.074 0.074"/></geometry><material name="m0.3"><color rgba="0.3 0.7 0.4 1"/></material></visual>
  </link>
  <joint name="balance_joint4" type="revolute">
    <parent link="balance_link3"/>
    <child link="balance_link4"/>
    <origin xyz="0.400 0.000 0.000" rpy="-0.1555 0.1412 0.0827"/>
    <axis xyz="0.98444 0.02125 0.17441"/>
    <limit lower="-2.0" upper="2.0" effort="15" velocity="1.5"/>
  </joint>
  <link name="balance_link4">
    <inertial>
      <origin xyz="0.0600 -0.0055 -0.0000" rpy="0 0 0"/>
      <mass value="2.000"/>
      <inertia ixx="0.001582" ixy="-0.000447" ixz="0.000029" iyy="0.002996" iyz="0.000008" izz="0.003125"/>
    </inertial>
    <visual><origin xyz="0.0600 0.0000 0.0000"/><geometry><box size="0.120 0.066 0.066"/></geometry><material name="m0.3"><color rgba="0.3 0.7 0.4 1"/></material></visual>
  </link>
  <joint name="balance_joint5" type="revolute">
    <parent link="balance_link4"/>
    <child link="balance_link5"/>
    <origin xyz="0.120 0.000 0.000" rpy="0.0765 0.1875 -0.0086"/>
    <axis xyz="-0.09057 0.98796 0.12542"/>
    <limit lower="-2.8" upper="2.8" effort="10" velocity="1.5"/>
  </joint>
  <link name="balance_link5">
    <inertial>
      <origin xyz="0.0500 0.0069 0.0248" rpy="0 0 0"/>
      <mass value="1.500"/>
      <inertia ixx="0.000842" ixy="-0.000001" ixz="-0.000035" iyy="0.001670" iyz="-0.000000" izz="0.001669"/>
    </inertial>
    <visual><origin xyz="0.0500 0.0000 0.0000"/><geometry><box size="0.100 0.058 0.058"/></geometry><material name="m0.3"><color rgba="0.3 0.7 0.4 1"/></material></visual>
  </link>
  <joint name="balance_joint6" type="revolute">
    <parent link="balance_link5"/>
    <child link="balance_link6"/>
    <origin xyz="0.100 0.000 0.000" rpy="-0.2106 -0.1259 -0.1225"/>
    <axis xyz="0.99582 -0.08488 -0.03365"/>
    <limit lower="-2.8" upper="2.8" effort="5" velocity="1.5"/>
  </joint>
  <link name="balance_link6">
    <inertial>
      <origin xyz="0.0400 -0.0116 -0.0044" rpy="0 0 0"/>
      <mass value="0.800"/>
      <inertia ixx="0.000375" ixy="0.000091" ixz="-0.000027" iyy="0.000555" iyz="0.000011" izz="0.000590"/>
    </inertial>
    <visual><origin xyz="0.0400 0.0000 0.0000"/><geometry><box size="0.080 0.050 0.050"/></geometry><material name="m0.3"><color rgba="0.3 0.7 0.4 1"/></material></visual>
  </link>
  <joint name="balance_tool_joint" type="fixed">
    <parent link="balance_link6"/>
    <child link="balance_tool"/>
    <origin xyz="0.080 0 0" rpy="0 0 0"/>
  </joint>
  <link name="balance_tool"/>
</robot>
