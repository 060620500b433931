<?xml version="1.0"?>
<!-- Cutting board: 32 x 18 x 2 cm green plastic slab, 700 g. Frame at its centre (also its centre of mass);
     the top face is at z = +0.01. -->
<robot name="cutting_board">
  <link name="cutting_board">
    <contact><lateral_friction value="0.9"/><rolling_friction value="0.001"/><spinning_friction value="0.001"/></contact>
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="0.001913" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.007863"/>
    </inertial>
    <visual><geometry><box size="0.32 0.18 0.02"/></geometry><material name="board_green"><color rgba="0.45 0.75 0.45 1"/></material></visual>
    <collision><geometry><box size="0.32 0.18 0.02"/></geometry></collision>
  </link>
</robot>
