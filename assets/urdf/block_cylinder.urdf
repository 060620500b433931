<?xml version="1.0"?>
<!-- Block variant: an upright cylinder, 5 cm diameter, 6 cm high, 110 g. Frame at its centre (also its
     centre of mass). -->
<robot name="block_cylinder">
  <link name="block_cylinder">
    <contact><lateral_friction value="1.0"/><rolling_friction value="0.001"/><spinning_friction value="0.001"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0.11"/>
      <!-- m(3r^2+h^2)/12 about x, y; m r^2 / 2 about z -->
      <inertia ixx="0.0000502" ixy="0" ixz="0" iyy="0.0000502" iyz="0" izz="0.0000344"/></inertial>
    <visual><geometry><cylinder radius="0.025" length="0.06"/></geometry><material name="cyl_orange"><color rgba="0.95 0.50 0.15 1"/></material></visual>
    <collision><geometry><cylinder radius="0.025" length="0.06"/></geometry></collision>
  </link>
</robot>
