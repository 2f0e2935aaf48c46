<?xml version="1.0"?>
<!--
  arns-pin gallery: a satellite with a 5-joint arm, a parallel gripper and a camera mast, written
  the way CAD exporters and hand edits leave URDFs. Its physics is valid (homogeneous boxes, SI
  units); its export habits are the ones arns-pin repairs on import
  (arns_pin/validation/repairs.py), each on purpose:
  - shoulder_yaw: <limit lower="0" upper="0" effort="0" velocity="0"/>, a CAD exporter's "not set";
  - shoulder_pitch: no <limit> at all;
  - wrist_pitch: a <limit> with effort and velocity but no lower/upper (urdfdom reads [0, 0]);
  - tool0: zero mass with a non-zero inertia, on a fixed joint;
  - base_link's visual names package://cad_export_satellite/meshes/base_link.STL, but the file is
    in cad_meshes/ beside this file (found by its name);
  - forearm's visual mesh exists nowhere (dropped; its collision box is drawn instead);
  - finger_right_joint mimics finger_left_joint (locked);
  - <transmission> and <gazebo> elements (ignored).
  arns-pin init also locks the gripper's fingers (40 mm of travel) and the camera mast (a short
  branch off the base), and plans with the five arm joints.
-->
<robot name="cad_export_satellite">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="200.0"/>
      <inertia ixx="21.333333" ixy="0" ixz="0" iyy="21.333333" iyz="0" izz="21.333333"/>
    </inertial>
    <visual><geometry><mesh filename="package://cad_export_satellite/meshes/base_link.STL"/></geometry><material name="gold"><color rgba="0.85 0.7 0.25 1"/></material></visual>
    <collision><geometry><box size="0.8 0.8 0.8"/></geometry></collision>
  </link>
  <joint name="shoulder_yaw" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder"/>
    <origin xyz="0.2 0.1 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0" effort="0" velocity="0"/>
  </joint>
  <link name="shoulder">
    <inertial>
      <origin xyz="0 0 0.08" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.020000" ixy="0" ixz="0" iyy="0.020000" iyz="0" izz="0.014400"/>
    </inertial>
    <visual><origin xyz="0 0 0.08"/><geometry><box size="0.12 0.12 0.16"/></geometry><material name="c"><color rgba="0.2 0.4 0.8 1"/></material></visual>
    <collision><origin xyz="0 0 0.08"/><geometry><box size="0.12 0.12 0.16"/></geometry></collision>
  </link>
  <joint name="shoulder_pitch" type="revolute">
    <parent link="shoulder"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0.16" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.013333" ixy="0" ixz="0" iyy="0.173333" iyz="0" izz="0.173333"/>
    </inertial>
    <visual><origin xyz="0.25 0 0"/><geometry><box size="0.5 0.1 0.1"/></geometry><material name="c"><color rgba="0.2 0.4 0.8 1"/></material></visual>
    <collision><origin xyz="0.25 0 0"/><geometry><box size="0.5 0.1 0.1"/></geometry></collision>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.5 0 0" rpy="0 0.3 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="40" velocity="1.5"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.005333" ixy="0" ixz="0" iyy="0.069333" iyz="0" izz="0.069333"/>
    </inertial>
    <visual><origin xyz="0.2 0 0"/><geometry><mesh filename="meshes/forearm_cover.dae"/></geometry></visual>
    <collision><origin xyz="0.2 0 0"/><geometry><box size="0.4 0.08 0.08"/></geometry></collision>
  </link>
  <joint name="wrist_pitch" type="revolute">
    <parent link="forearm"/>
    <child link="wrist"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="10" velocity="2"/>
  </joint>
  <link name="wrist">
    <inertial>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.001225" ixy="0" ixz="0" iyy="0.001413" iyz="0" izz="0.001413"/>
    </inertial>
    <visual><origin xyz="0.04 0 0"/><geometry><box size="0.08 0.07 0.07"/></geometry><material name="c"><color rgba="0.2 0.4 0.8 1"/></material></visual>
    <collision><origin xyz="0.04 0 0"/><geometry><box size="0.08 0.07 0.07"/></geometry></collision>
  </link>
  <joint name="wrist_roll" type="revolute">
    <parent link="wrist"/>
    <child link="hand"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="10" velocity="2"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001133" ixy="0" ixz="0" iyy="0.000833" iyz="0" izz="0.001367"/>
    </inertial>
    <visual><origin xyz="0.04 0 0"/><geometry><box size="0.08 0.1 0.06"/></geometry><material name="c"><color rgba="0.3 0.3 0.3 1"/></material></visual>
    <collision><origin xyz="0.04 0 0"/><geometry><box size="0.08 0.1 0.06"/></geometry></collision>
  </link>
  <joint name="tool0_joint" type="fixed">
    <parent link="hand"/>
    <child link="tool0"/>
    <origin xyz="0.12 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool0">
    <inertial>
      <mass value="0"/>
      <inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>
    </inertial>
  </link>
  <joint name="finger_left_joint" type="prismatic">
    <parent link="hand"/>
    <child link="finger_left"/>
    <origin xyz="0.08 0.02 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.1"/>
  </joint>
  <link name="finger_left">
    <inertial>
      <origin xyz="0.02 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.000004" ixy="0" ixz="0" iyy="0.000017" iyz="0" izz="0.000014"/>
    </inertial>
    <visual><origin xyz="0.02 0 0"/><geometry><box size="0.04 0.01 0.02"/></geometry><material name="c"><color rgba="0.3 0.3 0.3 1"/></material></visual>
    <collision><origin xyz="0.02 0 0"/><geometry><box size="0.04 0.01 0.02"/></geometry></collision>
  </link>
  <joint name="finger_right_joint" type="prismatic">
    <parent link="hand"/>
    <child link="finger_right"/>
    <origin xyz="0.08 -0.02 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.1"/>
    <mimic joint="finger_left_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="finger_right">
    <inertial>
      <origin xyz="0.02 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.000004" ixy="0" ixz="0" iyy="0.000017" iyz="0" izz="0.000014"/>
    </inertial>
    <visual><origin xyz="0.02 0 0"/><geometry><box size="0.04 0.01 0.02"/></geometry><material name="c"><color rgba="0.3 0.3 0.3 1"/></material></visual>
    <collision><origin xyz="0.02 0 0"/><geometry><box size="0.04 0.01 0.02"/></geometry></collision>
  </link>
  <joint name="mast_pan" type="revolute">
    <parent link="base_link"/>
    <child link="camera"/>
    <origin xyz="-0.3 -0.2 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="2" velocity="1"/>
  </joint>
  <link name="camera">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.000907" ixy="0" ixz="0" iyy="0.000907" iyz="0" izz="0.000480"/>
    </inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><box size="0.06 0.06 0.1"/></geometry><material name="c"><color rgba="0.1 0.1 0.1 1"/></material></visual>
    <collision><origin xyz="0 0 0.05"/><geometry><box size="0.06 0.06 0.1"/></geometry></collision>
  </link>
  <transmission name="shoulder_yaw_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_yaw"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_yaw_motor"><mechanicalReduction>100</mechanicalReduction></actuator>
  </transmission>
  <gazebo reference="base_link"><material>Gazebo/Gold</material></gazebo>
</robot>
