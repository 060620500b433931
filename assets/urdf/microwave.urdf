<?xml version="1.0"?>
<!-- Microwave oven 0.28 deep (x) x 0.34 wide (y) x 0.235 high on four feet, the control panel on the right (-y) of
     the front. Frame: footprint centre on the floor; the front faces -x. The door (0.235 wide, 2 cm thick) hinges
     on its left (+y) edge (revolute "door_joint" about -z at x=-0.15, y=+0.17: 0 = closed .. 1.75 rad = 100 deg).
     The vertical handle bar (link "door_handle", 1.2 cm square, 14 cm long) stands 2.5 cm in front of the door,
     2.5 cm from its free edge, 0.125 m up. -->
<robot name="microwave">
  <material name="mw_body"><color rgba="0.62 0.64 0.68 1"/></material>
  <material name="mw_panel"><color rgba="0.10 0.10 0.12 1"/></material>
  <material name="mw_door"><color rgba="0.25 0.28 0.32 1"/></material>
  <material name="mw_handle"><color rgba="0.85 0.85 0.88 1"/></material>

  <link name="microwave">
    <inertial><origin xyz="0.006301 -0.01299 0.1235"/><mass value="9.0"/><inertia ixx="1.952e-01" ixy="0" ixz="0" iyy="1.490e-01" iyz="0" izz="2.173e-01"/></inertial>
    <visual><origin xyz="0 0 0.02"/><geometry><box size="0.28 0.34 0.01"/></geometry><material name="mw_body"/></visual>
    <collision><origin xyz="0 0 0.02"/><geometry><box size="0.28 0.34 0.01"/></geometry></collision>
    <visual><origin xyz="0 0 0.23"/><geometry><box size="0.28 0.34 0.01"/></geometry><material name="mw_body"/></visual>
    <collision><origin xyz="0 0 0.23"/><geometry><box size="0.28 0.34 0.01"/></geometry></collision>
    <visual><origin xyz="0 0.165 0.125"/><geometry><box size="0.28 0.01 0.2"/></geometry><material name="mw_body"/></visual>
    <collision><origin xyz="0 0.165 0.125"/><geometry><box size="0.28 0.01 0.2"/></geometry></collision>
    <visual><origin xyz="0 -0.165 0.125"/><geometry><box size="0.28 0.01 0.2"/></geometry><material name="mw_body"/></visual>
    <collision><origin xyz="0 -0.165 0.125"/><geometry><box size="0.28 0.01 0.2"/></geometry></collision>
    <visual><origin xyz="0.135 0 0.125"/><geometry><box size="0.01 0.32 0.2"/></geometry><material name="mw_body"/></visual>
    <collision><origin xyz="0.135 0 0.125"/><geometry><box size="0.01 0.32 0.2"/></geometry></collision>
    <visual><origin xyz="-0.13 -0.1175 0.125"/><geometry><box size="0.02 0.105 0.22"/></geometry><material name="mw_panel"/></visual>
    <collision><origin xyz="-0.13 -0.1175 0.125"/><geometry><box size="0.02 0.105 0.22"/></geometry></collision>
    <visual><origin xyz="-0.11 -0.12 0.0075"/><geometry><box size="0.03 0.03 0.015"/></geometry><material name="mw_panel"/></visual>
    <collision><origin xyz="-0.11 -0.12 0.0075"/><geometry><box size="0.03 0.03 0.015"/></geometry></collision>
    <visual><origin xyz="0.11 -0.12 0.0075"/><geometry><box size="0.03 0.03 0.015"/></geometry><material name="mw_panel"/></visual>
    <collision><origin xyz="0.11 -0.12 0.0075"/><geometry><box size="0.03 0.03 0.015"/></geometry></collision>
    <visual><origin xyz="-0.11 0.12 0.0075"/><geometry><box size="0.03 0.03 0.015"/></geometry><material name="mw_panel"/></visual>
    <collision><origin xyz="-0.11 0.12 0.0075"/><geometry><box size="0.03 0.03 0.015"/></geometry></collision>
    <visual><origin xyz="0.11 0.12 0.0075"/><geometry><box size="0.03 0.03 0.015"/></geometry><material name="mw_panel"/></visual>
    <collision><origin xyz="0.11 0.12 0.0075"/><geometry><box size="0.03 0.03 0.015"/></geometry></collision>
  </link>

  <joint name="door_joint" type="revolute">
    <parent link="microwave"/>
    <child link="door"/>
    <origin xyz="-0.15 0.17 0.015" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0.0" upper="1.75" effort="10.0" velocity="2.0"/>
    <dynamics damping="0.3" friction="0.05"/>
  </joint>

  <link name="door">
    <inertial><origin xyz="0 -0.1175 0.11"/><mass value="0.9"/><inertia ixx="7.449e-03" ixy="0" ixz="0" iyy="3.337e-03" iyz="0" izz="4.172e-03"/></inertial>
    <visual><origin xyz="0 -0.1175 0.11"/><geometry><box size="0.02 0.235 0.21"/></geometry><material name="mw_door"/></visual>
    <collision><origin xyz="0 -0.1175 0.11"/><geometry><box size="0.02 0.235 0.21"/></geometry></collision>
  </link>

  <joint name="door_handle_joint" type="fixed">
    <parent link="door"/>
    <child link="door_handle"/>
    <origin xyz="-0.0285 -0.21 0.11" rpy="0 0 0"/>
  </joint>

  <link name="door_handle">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><origin xyz="0.004868 0 0"/><mass value="0.05"/><inertia ixx="1.007e-04" ixy="0" ixz="0" iyy="1.046e-04" iyz="0" izz="5.046e-06"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><box size="0.012 0.012 0.14"/></geometry><material name="mw_handle"/></visual>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.012 0.012 0.14"/></geometry></collision>
    <visual><origin xyz="0.0185 0 0.055"/><geometry><box size="0.025 0.012 0.012"/></geometry><material name="mw_handle"/></visual>
    <collision><origin xyz="0.0185 0 0.055"/><geometry><box size="0.025 0.012 0.012"/></geometry></collision>
    <visual><origin xyz="0.0185 0 -0.055"/><geometry><box size="0.025 0.012 0.012"/></geometry><material name="mw_handle"/></visual>
    <collision><origin xyz="0.0185 0 -0.055"/><geometry><box size="0.025 0.012 0.012"/></geometry></collision>
  </link>
</robot>
