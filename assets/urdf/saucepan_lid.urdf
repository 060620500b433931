<?xml version="1.0"?>
<!-- Saucepan lid: a 19 cm disc, 6 mm thick, resting on the saucepan's rim, with a knob on a stem at its
     centre (stem 1.2 cm diameter, 1.5 cm high; knob 2.4 cm diameter, 2 cm high: the fingers close on it).
     Frame at the disc centre (also its centre of mass, approximately: the knob is 10 % of the mass);
     the disc's bottom face is at z = -0.003, the knob's top at z = +0.038. 320 g. -->
<robot name="saucepan_lid">
  <material name="lid_glass"><color rgba="0.70 0.80 0.86 1"/></material>
  <material name="lid_knob"><color rgba="0.08 0.08 0.10 1"/></material>
  <link name="saucepan_lid">
    <contact><lateral_friction value="0.9"/><rolling_friction value="0.001"/><spinning_friction value="0.001"/></contact>
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.32"/>
      <!-- thin disc: m r^2 / 4 about x, y; m r^2 / 2 about z -->
      <inertia ixx="0.000722" ixy="0" ixz="0" iyy="0.000722" iyz="0" izz="0.001444"/>
    </inertial>
    <visual><geometry><cylinder radius="0.095" length="0.006"/></geometry><material name="lid_glass"/></visual>
    <collision><geometry><cylinder radius="0.095" length="0.006"/></geometry></collision>
    <visual><origin xyz="0 0 0.0105"/><geometry><cylinder radius="0.006" length="0.015"/></geometry><material name="lid_knob"/></visual>
    <collision><origin xyz="0 0 0.0105"/><geometry><cylinder radius="0.006" length="0.015"/></geometry></collision>
    <visual><origin xyz="0 0 0.028"/><geometry><cylinder radius="0.012" length="0.02"/></geometry><material name="lid_knob"/></visual>
    <collision><origin xyz="0 0 0.028"/><geometry><cylinder radius="0.012" length="0.02"/></geometry></collision>
  </link>
</robot>
