<?xml version="1.0"?>
<!-- Block variant: a 12 x 3 x 3 cm bar lying along x, 90 g. Frame at its centre (also its centre of mass). -->
<robot name="block_bar">
  <link name="block_bar">
    <contact><lateral_friction value="1.0"/><rolling_friction value="0.0001"/><spinning_friction value="0.001"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0.09"/>
      <inertia ixx="0.0000135" ixy="0" ixz="0" iyy="0.0001148" iyz="0" izz="0.0001148"/></inertial>
    <visual><geometry><box size="0.12 0.03 0.03"/></geometry><material name="bar_purple"><color rgba="0.55 0.25 0.70 1"/></material></visual>
    <collision><geometry><box size="0.12 0.03 0.03"/></geometry></collision>
  </link>
</robot>
