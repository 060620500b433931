<?xml version="1.0"?>
<!-- One pouring particle: a 1.4 cm bead (radius 7 mm), 3 g, no bounce. Frame at its centre. -->
<robot name="particle">
  <link name="particle">
    <contact><lateral_friction value="0.4"/><rolling_friction value="0.002"/><spinning_friction value="0.002"/>
      <restitution value="0.0"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0.003"/>
      <!-- 2/5 m r^2 -->
      <inertia ixx="0.0000000588" ixy="0" ixz="0" iyy="0.0000000588" iyz="0" izz="0.0000000588"/></inertial>
    <visual><geometry><sphere radius="0.007"/></geometry><material name="bead_amber"><color rgba="0.95 0.65 0.10 1"/></material></visual>
    <collision><geometry><sphere radius="0.007"/></geometry></collision>
  </link>
</robot>
