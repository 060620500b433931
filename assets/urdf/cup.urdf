<?xml version="1.0"?>
<!-- Cup: 6.4 cm outer diameter (graspable across: Panda fingers open 8 cm), 8.5 cm high, 6 mm wall
     (16 box segments), 8 mm bottom, 120 g.
     Frame (and centre of mass, approximately) at the centre of its bounding cylinder: the bottom face
     is at z = -0.0425, the rim at z = +0.0425. Open top; inner radius 2.6 cm. -->
<robot name="cup">
  <material name="cup_teal"><color rgba="0.10 0.62 0.60 1"/></material>
  <link name="cup">
    <contact><lateral_friction value="1.0"/><rolling_friction value="0.0001"/><spinning_friction value="0.001"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0.12"/>
      <inertia ixx="0.0000824" ixy="0" ixz="0" iyy="0.0000824" iyz="0" izz="0.0000983"/></inertial>
    <visual><origin xyz="0 0 -0.0385"/><geometry><cylinder radius="0.0310" length="0.008"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0 0 -0.0385"/><geometry><cylinder radius="0.0310" length="0.008"/></geometry></collision>
    <visual><origin xyz="0.02900 0.00000 0.00400" rpy="0 0 0.00000"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0.02900 0.00000 0.00400" rpy="0 0 0.00000"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="0.02679 0.01110 0.00400" rpy="0 0 0.39270"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0.02679 0.01110 0.00400" rpy="0 0 0.39270"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="0.02051 0.02051 0.00400" rpy="0 0 0.78540"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0.02051 0.02051 0.00400" rpy="0 0 0.78540"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="0.01110 0.02679 0.00400" rpy="0 0 1.17810"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0.01110 0.02679 0.00400" rpy="0 0 1.17810"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="0.00000 0.02900 0.00400" rpy="0 0 1.57080"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0.00000 0.02900 0.00400" rpy="0 0 1.57080"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="-0.01110 0.02679 0.00400" rpy="0 0 1.96350"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="-0.01110 0.02679 0.00400" rpy="0 0 1.96350"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="-0.02051 0.02051 0.00400" rpy="0 0 2.35619"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="-0.02051 0.02051 0.00400" rpy="0 0 2.35619"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="-0.02679 0.01110 0.00400" rpy="0 0 2.74889"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="-0.02679 0.01110 0.00400" rpy="0 0 2.74889"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="-0.02900 0.00000 0.00400" rpy="0 0 3.14159"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="-0.02900 0.00000 0.00400" rpy="0 0 3.14159"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="-0.02679 -0.01110 0.00400" rpy="0 0 3.53429"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="-0.02679 -0.01110 0.00400" rpy="0 0 3.53429"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="-0.02051 -0.02051 0.00400" rpy="0 0 3.92699"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="-0.02051 -0.02051 0.00400" rpy="0 0 3.92699"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="-0.01110 -0.02679 0.00400" rpy="0 0 4.31969"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="-0.01110 -0.02679 0.00400" rpy="0 0 4.31969"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="-0.00000 -0.02900 0.00400" rpy="0 0 4.71239"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="-0.00000 -0.02900 0.00400" rpy="0 0 4.71239"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="0.01110 -0.02679 0.00400" rpy="0 0 5.10509"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0.01110 -0.02679 0.00400" rpy="0 0 5.10509"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="0.02051 -0.02051 0.00400" rpy="0 0 5.49779"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0.02051 -0.02051 0.00400" rpy="0 0 5.49779"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
    <visual><origin xyz="0.02679 -0.01110 0.00400" rpy="0 0 5.89049"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry><material name="cup_teal"/></visual>
    <collision><origin xyz="0.02679 -0.01110 0.00400" rpy="0 0 5.89049"/><geometry><box size="0.0060 0.0135 0.0770"/></geometry></collision>
  </link>
</robot>
