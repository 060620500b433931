<?xml version="1.0"?>
<!-- Flat disc: radius 9 cm, 1.5 cm high, 400 g. Frame at the disc centre (also its centre of mass). -->
<robot name="plate">
  <link name="plate">
    <contact>
      <lateral_friction value="0.9"/>
      <rolling_friction value="0.001"/>
      <spinning_friction value="0.001"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <!-- solid cylinder: m(3r^2+h^2)/12 about x,y; m r^2 / 2 about z -->
      <inertia ixx="0.00081757" ixy="0" ixz="0" iyy="0.00081757" iyz="0" izz="0.00162"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="0.09" length="0.015"/></geometry>
      <material name="plate_blue"><color rgba="0.25 0.45 0.85 1"/></material>
    </visual>
    <visual>
      <!-- white rim band on top so the disc reads as a plate -->
      <origin xyz="0 0 0.0076"/>
      <geometry><cylinder radius="0.07" length="0.0002"/></geometry>
      <material name="plate_white"><color rgba="0.95 0.95 0.95 1"/></material>
    </visual>
    <collision>
      <geometry><cylinder radius="0.09" length="0.015"/></geometry>
    </collision>
  </link>
</robot>
