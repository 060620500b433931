<?xml version="1.0"?>
<!-- Storage box 0.20 deep (x) x 0.26 wide (y) x 0.10 high with a hinged lid. Frame: footprint centre on the floor;
     the front faces -x. The lid hinges on the back top edge (revolute "lid_joint" about +y at x=+0.10, z=0.10:
     0 = closed .. 1.92 rad = 110 deg; past 90 deg gravity holds it open against the limit). The grip tab
     (link "lid_handle", 3 x 8 cm, 1.2 cm thick) sticks out 3 cm in front of the lid's front edge. -->
<robot name="box_hinged_lid">
  <material name="box_body"><color rgba="0.20 0.45 0.62 1"/></material>
  <material name="box_lid"><color rgba="0.14 0.32 0.50 1"/></material>
  <material name="box_tab"><color rgba="0.95 0.80 0.15 1"/></material>

  <link name="box">
    <inertial><origin xyz="0 0 0.03518"/><mass value="0.9"/><inertia ixx="8.201e-03" ixy="0" ixz="0" iyy="5.597e-03" iyz="0" izz="1.198e-02"/></inertial>
    <visual><origin xyz="0 0 0.005"/><geometry><box size="0.2 0.26 0.01"/></geometry><material name="box_body"/></visual>
    <collision><origin xyz="0 0 0.005"/><geometry><box size="0.2 0.26 0.01"/></geometry></collision>
    <visual><origin xyz="0 0.125 0.055"/><geometry><box size="0.2 0.01 0.09"/></geometry><material name="box_body"/></visual>
    <collision><origin xyz="0 0.125 0.055"/><geometry><box size="0.2 0.01 0.09"/></geometry></collision>
    <visual><origin xyz="0 -0.125 0.055"/><geometry><box size="0.2 0.01 0.09"/></geometry><material name="box_body"/></visual>
    <collision><origin xyz="0 -0.125 0.055"/><geometry><box size="0.2 0.01 0.09"/></geometry></collision>
    <visual><origin xyz="0.095 0 0.055"/><geometry><box size="0.01 0.24 0.09"/></geometry><material name="box_body"/></visual>
    <collision><origin xyz="0.095 0 0.055"/><geometry><box size="0.01 0.24 0.09"/></geometry></collision>
    <visual><origin xyz="-0.095 0 0.055"/><geometry><box size="0.01 0.24 0.09"/></geometry><material name="box_body"/></visual>
    <collision><origin xyz="-0.095 0 0.055"/><geometry><box size="0.01 0.24 0.09"/></geometry></collision>
  </link>

  <joint name="lid_joint" type="revolute">
    <parent link="box"/>
    <child link="lid"/>
    <origin xyz="0.1 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="1.92" effort="5.0" velocity="2.0"/>
    <dynamics damping="0.05" friction="0.03"/>
  </joint>

  <link name="lid">
    <inertial><origin xyz="-0.105 0 0.006"/><mass value="0.25"/><inertia ixx="1.522e-03" ixy="0" ixz="0" iyy="9.217e-04" iyz="0" izz="2.437e-03"/></inertial>
    <visual><origin xyz="-0.105 0 0.006"/><geometry><box size="0.21 0.27 0.012"/></geometry><material name="box_lid"/></visual>
    <collision><origin xyz="-0.105 0 0.006"/><geometry><box size="0.21 0.27 0.012"/></geometry></collision>
  </link>

  <joint name="lid_handle_joint" type="fixed">
    <parent link="lid"/>
    <child link="lid_handle"/>
    <origin xyz="-0.225 0 0.006" rpy="0 0 0"/>
  </joint>

  <link name="lid_handle">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="1.091e-05" ixy="0" ixz="0" iyy="1.740e-06" iyz="0" izz="1.217e-05"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><box size="0.03 0.08 0.012"/></geometry><material name="box_tab"/></visual>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.03 0.08 0.012"/></geometry></collision>
  </link>
</robot>
