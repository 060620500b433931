<?xml version="1.0"?>
<!-- 4.5 cm cube, 80 g. Frame at the cube centre (also its centre of mass). -->
<robot name="block">
  <link name="block">
    <contact>
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0001"/>
      <spinning_friction value="0.001"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.08"/>
      <!-- m * a^2 / 6 -->
      <inertia ixx="0.000027" ixy="0" ixz="0" iyy="0.000027" iyz="0" izz="0.000027"/>
    </inertial>
    <visual>
      <geometry><box size="0.045 0.045 0.045"/></geometry>
      <material name="red"><color rgba="0.85 0.12 0.10 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.045 0.045 0.045"/></geometry>
    </collision>
  </link>
</robot>
