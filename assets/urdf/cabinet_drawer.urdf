<?xml version="1.0"?>
<!-- Small cabinet (0.30 deep along x, 0.36 wide along y, 0.32 high) with one drawer in its upper half.
     Frame: centre of the footprint on the floor; the front faces -x. The drawer slides out along -x
     (prismatic joint "drawer_joint", 0 = closed .. 0.18 m). The handle bar (along y, 12 cm long,
     1.5 cm square) sits on two standoffs, its centre 5 cm in front of the drawer front, 0.22 m up. -->
<robot name="cabinet_drawer">
  <material name="cabinet_wood"><color rgba="0.55 0.38 0.22 1"/></material>
  <material name="drawer_wood"><color rgba="0.80 0.66 0.45 1"/></material>
  <material name="handle_metal"><color rgba="0.15 0.15 0.17 1"/></material>

  <link name="cabinet">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.15" ixy="0" ixz="0" iyy="0.15" iyz="0" izz="0.15"/>
    </inertial>
    <!-- bottom -->
    <visual><origin xyz="0 0 0.0075"/><geometry><box size="0.30 0.36 0.015"/></geometry><material name="cabinet_wood"/></visual>
    <collision><origin xyz="0 0 0.0075"/><geometry><box size="0.30 0.36 0.015"/></geometry></collision>
    <!-- top -->
    <visual><origin xyz="0 0 0.3125"/><geometry><box size="0.30 0.36 0.015"/></geometry><material name="cabinet_wood"/></visual>
    <collision><origin xyz="0 0 0.3125"/><geometry><box size="0.30 0.36 0.015"/></geometry></collision>
    <!-- sides -->
    <visual><origin xyz="0 0.1725 0.16"/><geometry><box size="0.30 0.015 0.29"/></geometry><material name="cabinet_wood"/></visual>
    <collision><origin xyz="0 0.1725 0.16"/><geometry><box size="0.30 0.015 0.29"/></geometry></collision>
    <visual><origin xyz="0 -0.1725 0.16"/><geometry><box size="0.30 0.015 0.29"/></geometry><material name="cabinet_wood"/></visual>
    <collision><origin xyz="0 -0.1725 0.16"/><geometry><box size="0.30 0.015 0.29"/></geometry></collision>
    <!-- back -->
    <visual><origin xyz="0.1425 0 0.16"/><geometry><box size="0.015 0.33 0.29"/></geometry><material name="cabinet_wood"/></visual>
    <collision><origin xyz="0.1425 0 0.16"/><geometry><box size="0.015 0.33 0.29"/></geometry></collision>
    <!-- shelf the drawer runs on, and the closed front of the lower compartment -->
    <visual><origin xyz="-0.0075 0 0.155"/><geometry><box size="0.285 0.33 0.01"/></geometry><material name="cabinet_wood"/></visual>
    <collision><origin xyz="-0.0075 0 0.155"/><geometry><box size="0.285 0.33 0.01"/></geometry></collision>
    <visual><origin xyz="-0.1425 0 0.0825"/><geometry><box size="0.015 0.33 0.135"/></geometry><material name="cabinet_wood"/></visual>
    <collision><origin xyz="-0.1425 0 0.0825"/><geometry><box size="0.015 0.33 0.135"/></geometry></collision>
  </link>

  <joint name="drawer_joint" type="prismatic">
    <parent link="cabinet"/>
    <child link="drawer"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.0" upper="0.18" effort="100" velocity="1.0"/>
    <dynamics damping="5.0" friction="0.5"/>
  </joint>

  <!-- Open box 0.25 deep x 0.30 wide x 0.10 high; its link frame coincides with the cabinet frame when closed. -->
  <link name="drawer">
    <contact><lateral_friction value="0.6"/></contact>
    <inertial>
      <origin xyz="-0.04 0 0.20" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.006" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.008"/>
    </inertial>
    <!-- front panel -->
    <visual><origin xyz="-0.1425 0 0.225"/><geometry><box size="0.015 0.32 0.13"/></geometry><material name="drawer_wood"/></visual>
    <collision><origin xyz="-0.1425 0 0.225"/><geometry><box size="0.015 0.32 0.13"/></geometry></collision>
    <!-- bottom -->
    <visual><origin xyz="-0.0175 0 0.167"/><geometry><box size="0.235 0.30 0.01"/></geometry><material name="drawer_wood"/></visual>
    <collision><origin xyz="-0.0175 0 0.167"/><geometry><box size="0.235 0.30 0.01"/></geometry></collision>
    <!-- sides -->
    <visual><origin xyz="-0.0175 0.145 0.212"/><geometry><box size="0.235 0.01 0.10"/></geometry><material name="drawer_wood"/></visual>
    <collision><origin xyz="-0.0175 0.145 0.212"/><geometry><box size="0.235 0.01 0.10"/></geometry></collision>
    <visual><origin xyz="-0.0175 -0.145 0.212"/><geometry><box size="0.235 0.01 0.10"/></geometry><material name="drawer_wood"/></visual>
    <collision><origin xyz="-0.0175 -0.145 0.212"/><geometry><box size="0.235 0.01 0.10"/></geometry></collision>
    <!-- back -->
    <visual><origin xyz="0.095 0 0.212"/><geometry><box size="0.01 0.28 0.10"/></geometry><material name="drawer_wood"/></visual>
    <collision><origin xyz="0.095 0 0.212"/><geometry><box size="0.01 0.28 0.10"/></geometry></collision>
  </link>

  <joint name="drawer_handle_joint" type="fixed">
    <parent link="drawer"/>
    <child link="drawer_handle"/>
    <origin xyz="-0.20 0 0.22" rpy="0 0 0"/>
  </joint>

  <!-- Frame at the bar centre; bar along y; standoffs reach back (+x) to the drawer front. -->
  <link name="drawer_handle">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial>
      <origin xyz="0.01 0 0" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00006" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00006"/>
    </inertial>
    <visual><geometry><box size="0.015 0.12 0.015"/></geometry><material name="handle_metal"/></visual>
    <collision><geometry><box size="0.015 0.12 0.015"/></geometry></collision>
    <visual><origin xyz="0.025 0.05 0"/><geometry><box size="0.05 0.015 0.015"/></geometry><material name="handle_metal"/></visual>
    <collision><origin xyz="0.025 0.05 0"/><geometry><box size="0.05 0.015 0.015"/></geometry></collision>
    <visual><origin xyz="0.025 -0.05 0"/><geometry><box size="0.05 0.015 0.015"/></geometry><material name="handle_metal"/></visual>
    <collision><origin xyz="0.025 -0.05 0"/><geometry><box size="0.05 0.015 0.015"/></geometry></collision>
  </link>
</robot>
