<?xml version="1.0"?>
<!--
  arns-pin gallery: a 4-joint arm as Bullet's and SPART's example files write one. Its root link
  has zero mass but a non-zero inertia (a placeholder for "the world": the arm was exported
  fixed-base), and its revolute joints carry no <limit>. arns-pin repairs both on import
  (arns_pin/validation/repairs.py): the root's inertia is dropped and the joints are unlimited;
  the root then has no mass, so `arns-pin init` mounts the arm on a satellite ([robot.base]).
  Homogeneous boxes, SI units.
-->
<robot name="massless_root_arm">
  <link name="arm_base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
    <visual><geometry><cylinder radius="0.08" length="0.05"/></geometry></visual>
  </link>
  <joint name="j1" type="revolute">
    <parent link="arm_base"/>
    <child link="l1"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="l1">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.016667" ixy="0" ixz="0" iyy="0.016667" iyz="0" izz="0.006667"/>
    </inertial>
    <visual><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.1 0.2"/></geometry></visual>
  </link>
  <joint name="j2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="l2">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.0425" ixy="0" ixz="0" iyy="0.0425" iyz="0" izz="0.005"/>
    </inertial>
    <visual><origin xyz="0 0 0.2"/><geometry><box size="0.1 0.1 0.4"/></geometry></visual>
  </link>
  <joint name="j3" type="revolute">
    <parent link="l2"/>
    <child link="l3"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="l3">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.016" ixy="0" ixz="0" iyy="0.016" iyz="0" izz="0.002"/>
    </inertial>
    <visual><origin xyz="0 0 0.15"/><geometry><box size="0.08 0.08 0.3"/></geometry></visual>
  </link>
  <joint name="j4" type="revolute">
    <parent link="l3"/>
    <child link="l4"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="l4">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001367" ixy="0" ixz="0" iyy="0.001367" iyz="0" izz="0.000900"/>
    </inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><box size="0.06 0.06 0.1"/></geometry></visual>
  </link>
</robot>
