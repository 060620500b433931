<?xml version="1.0"?>
<!-- Reach target: a weighted foot (6 cm disc, 6 mm), a thin post (8 mm, 12 cm) and, on a fixed joint, the
     marker: a 3 cm orange ball whose centre is 0.14 m above the table. Load with a fixed base.
     Frame at the centre of the foot's bottom face. -->
<robot name="target">
  <material name="target_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <link name="target">
    <inertial><origin xyz="0 0 0.02"/><mass value="0.3"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0 0 0.003"/><geometry><cylinder radius="0.03" length="0.006"/></geometry><material name="target_grey"/></visual>
    <collision><origin xyz="0 0 0.003"/><geometry><cylinder radius="0.03" length="0.006"/></geometry></collision>
    <visual><origin xyz="0 0 0.066"/><geometry><cylinder radius="0.004" length="0.12"/></geometry><material name="target_grey"/></visual>
    <collision><origin xyz="0 0 0.066"/><geometry><cylinder radius="0.004" length="0.12"/></geometry></collision>
  </link>
  <joint name="marker_joint" type="fixed">
    <parent link="target"/>
    <child link="marker"/>
    <origin xyz="0 0 0.14"/>
  </joint>
  <link name="marker">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/>
      <inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000001" iyz="0" izz="0.000001"/></inertial>
    <visual><geometry><sphere radius="0.015"/></geometry><material name="target_orange"><color rgba="1.0 0.45 0.05 1"/></material></visual>
    <collision><geometry><sphere radius="0.015"/></geometry></collision>
  </link>
</robot>
