<?xml version="1.0"?>
<!-- A small door (0.33 wide x 0.34 high x 2 cm) in a fixed frame 0.44 wide, 0.41 high, standing on a base plate.
     Frame: footprint centre on the floor; the front faces -x. The door hinges on its +y edge (revolute
     "door_joint" about -z at y=+0.165: 0 = closed .. 1.75 rad = 100 deg, swinging towards -x). The vertical handle
     bar (link "door_handle", 1.5 cm square, 12 cm long) stands 2.5 cm in front of the door, 4 cm from its free
     edge, its centre 0.19 m up. -->
<robot name="door">
  <material name="frame_wood"><color rgba="0.35 0.22 0.12 1"/></material>
  <material name="door_panel"><color rgba="0.85 0.88 0.80 1"/></material>
  <material name="handle_metal"><color rgba="0.15 0.15 0.17 1"/></material>

  <link name="frame">
    <inertial><origin xyz="0 0 0.1342"/><mass value="4.0"/><inertia ixx="1.926e-01" ixy="0" ixz="0" iyy="9.991e-02" iyz="0" izz="9.973e-02"/></inertial>
    <visual><origin xyz="0 0 0.01"/><geometry><box size="0.14 0.44 0.02"/></geometry><material name="frame_wood"/></visual>
    <collision><origin xyz="0 0 0.01"/><geometry><box size="0.14 0.44 0.02"/></geometry></collision>
    <visual><origin xyz="0 0.2025 0.2"/><geometry><box size="0.03 0.035 0.36"/></geometry><material name="frame_wood"/></visual>
    <collision><origin xyz="0 0.2025 0.2"/><geometry><box size="0.03 0.035 0.36"/></geometry></collision>
    <visual><origin xyz="0 -0.2025 0.2"/><geometry><box size="0.03 0.035 0.36"/></geometry><material name="frame_wood"/></visual>
    <collision><origin xyz="0 -0.2025 0.2"/><geometry><box size="0.03 0.035 0.36"/></geometry></collision>
    <visual><origin xyz="0 0 0.395"/><geometry><box size="0.03 0.44 0.03"/></geometry><material name="frame_wood"/></visual>
    <collision><origin xyz="0 0 0.395"/><geometry><box size="0.03 0.44 0.03"/></geometry></collision>
  </link>

  <joint name="door_joint" type="revolute">
    <parent link="frame"/>
    <child link="door"/>
    <origin xyz="-0.005 0.165 0.025" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0.0" upper="1.75" effort="10.0" velocity="2.0"/>
    <dynamics damping="0.5" friction="0.1"/>
  </joint>

  <link name="door">
    <inertial><origin xyz="0 -0.165 0.17"/><mass value="1.2"/><inertia ixx="2.245e-02" ixy="0" ixz="0" iyy="1.160e-02" iyz="0" izz="1.093e-02"/></inertial>
    <visual><origin xyz="0 -0.165 0.17"/><geometry><box size="0.02 0.33 0.34"/></geometry><material name="door_panel"/></visual>
    <collision><origin xyz="0 -0.165 0.17"/><geometry><box size="0.02 0.33 0.34"/></geometry></collision>
  </link>

  <joint name="door_handle_joint" type="fixed">
    <parent link="door"/>
    <child link="door_handle"/>
    <origin xyz="-0.0425 -0.29 0.165" rpy="0 0 0"/>
  </joint>

  <link name="door_handle">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><origin xyz="0.0075 0 0"/><mass value="0.06"/><inertia ixx="9.950e-05" ixy="0" ixz="0" iyy="1.074e-04" iyz="0" izz="1.012e-05"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><box size="0.015 0.015 0.12"/></geometry><material name="handle_metal"/></visual>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.015 0.015 0.12"/></geometry></collision>
    <visual><origin xyz="0.0225 0 0.05"/><geometry><box size="0.03 0.015 0.015"/></geometry><material name="handle_metal"/></visual>
    <collision><origin xyz="0.0225 0 0.05"/><geometry><box size="0.03 0.015 0.015"/></geometry></collision>
    <visual><origin xyz="0.0225 0 -0.05"/><geometry><box size="0.03 0.015 0.015"/></geometry><material name="handle_metal"/></visual>
    <collision><origin xyz="0.0225 0 -0.05"/><geometry><box size="0.03 0.015 0.015"/></geometry></collision>
  </link>
</robot>
