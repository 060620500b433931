<?xml version="1.0"?>
<!-- Kitchen knife lying flat: handle 10 x 2.2 x 1.8 cm (black), blade 15 x 2.8 x 0.3 cm (steel) along +x,
     their bottom faces level. Frame at the handle centre (the handle's bottom face at z = -0.009);
     the centre of mass lies between handle and blade. 120 g. -->
<robot name="knife">
  <material name="knife_handle"><color rgba="0.12 0.10 0.10 1"/></material>
  <material name="knife_blade"><color rgba="0.78 0.80 0.84 1"/></material>
  <link name="knife">
    <contact><lateral_friction value="0.8"/><rolling_friction value="0.0001"/><spinning_friction value="0.001"/></contact>
    <inertial>
      <!-- handle 60 g at x = 0, blade 60 g at x = 0.125 -->
      <origin xyz="0.0625 0 -0.0035"/>
      <mass value="0.12"/>
      <inertia ixx="0.0000115" ixy="0" ixz="0" iyy="0.000360" iyz="0" izz="0.000365"/>
    </inertial>
    <visual><geometry><box size="0.10 0.022 0.018"/></geometry><material name="knife_handle"/></visual>
    <collision><geometry><box size="0.10 0.022 0.018"/></geometry></collision>
    <visual><origin xyz="0.125 0 -0.0075"/><geometry><box size="0.15 0.028 0.003"/></geometry><material name="knife_blade"/></visual>
    <collision><origin xyz="0.125 0 -0.0075"/><geometry><box size="0.15 0.028 0.003"/></geometry></collision>
  </link>
</robot>
