<?xml version="1.0"?>
<!-- Saucepan: 18 cm outer diameter, 8 cm high, 8 mm wall (20 box segments), 1 cm bottom, a 12 cm
     handle along +x at rim height; 1 kg. Frame (and centre of mass, approximately) at the centre of
     the bottom face: the rim is at z = 0.08. The lid (saucepan_lid.urdf) rests on the rim. -->
<robot name="saucepan">
  <material name="pan_steel"><color rgba="0.42 0.44 0.50 1"/></material>
  <material name="pan_handle"><color rgba="0.10 0.10 0.12 1"/></material>
  <link name="saucepan">
    <contact><lateral_friction value="0.9"/><rolling_friction value="0.001"/><spinning_friction value="0.001"/></contact>
    <inertial><origin xyz="0 0 0.040"/><mass value="1.0"/>
      <inertia ixx="0.005565" ixy="0" ixz="0" iyy="0.005565" iyz="0" izz="0.006075"/></inertial>
    <visual><origin xyz="0 0 0.005"/><geometry><cylinder radius="0.0880" length="0.01"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0 0 0.005"/><geometry><cylinder radius="0.0880" length="0.01"/></geometry></collision>
    <visual><origin xyz="0.08600 0.00000 0.04500" rpy="0 0 0.00000"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.08600 0.00000 0.04500" rpy="0 0 0.00000"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.08179 0.02658 0.04500" rpy="0 0 0.31416"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.08179 0.02658 0.04500" rpy="0 0 0.31416"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.06958 0.05055 0.04500" rpy="0 0 0.62832"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.06958 0.05055 0.04500" rpy="0 0 0.62832"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.05055 0.06958 0.04500" rpy="0 0 0.94248"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.05055 0.06958 0.04500" rpy="0 0 0.94248"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.02658 0.08179 0.04500" rpy="0 0 1.25664"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.02658 0.08179 0.04500" rpy="0 0 1.25664"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.00000 0.08600 0.04500" rpy="0 0 1.57080"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.00000 0.08600 0.04500" rpy="0 0 1.57080"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.02658 0.08179 0.04500" rpy="0 0 1.88496"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.02658 0.08179 0.04500" rpy="0 0 1.88496"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.05055 0.06958 0.04500" rpy="0 0 2.19911"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.05055 0.06958 0.04500" rpy="0 0 2.19911"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.06958 0.05055 0.04500" rpy="0 0 2.51327"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.06958 0.05055 0.04500" rpy="0 0 2.51327"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.08179 0.02658 0.04500" rpy="0 0 2.82743"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.08179 0.02658 0.04500" rpy="0 0 2.82743"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.08600 0.00000 0.04500" rpy="0 0 3.14159"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.08600 0.00000 0.04500" rpy="0 0 3.14159"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.08179 -0.02658 0.04500" rpy="0 0 3.45575"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.08179 -0.02658 0.04500" rpy="0 0 3.45575"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.06958 -0.05055 0.04500" rpy="0 0 3.76991"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.06958 -0.05055 0.04500" rpy="0 0 3.76991"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.05055 -0.06958 0.04500" rpy="0 0 4.08407"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.05055 -0.06958 0.04500" rpy="0 0 4.08407"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.02658 -0.08179 0.04500" rpy="0 0 4.39823"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.02658 -0.08179 0.04500" rpy="0 0 4.39823"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="-0.00000 -0.08600 0.04500" rpy="0 0 4.71239"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="-0.00000 -0.08600 0.04500" rpy="0 0 4.71239"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.02658 -0.08179 0.04500" rpy="0 0 5.02655"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.02658 -0.08179 0.04500" rpy="0 0 5.02655"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.05055 -0.06958 0.04500" rpy="0 0 5.34071"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.05055 -0.06958 0.04500" rpy="0 0 5.34071"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.06958 -0.05055 0.04500" rpy="0 0 5.65487"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.06958 -0.05055 0.04500" rpy="0 0 5.65487"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.08179 -0.02658 0.04500" rpy="0 0 5.96903"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry><material name="pan_steel"/></visual>
    <collision><origin xyz="0.08179 -0.02658 0.04500" rpy="0 0 5.96903"/><geometry><box size="0.0080 0.0292 0.0700"/></geometry></collision>
    <visual><origin xyz="0.150 0 0.065"/><geometry><box size="0.12 0.025 0.02"/></geometry><material name="pan_handle"/></visual>
    <collision><origin xyz="0.150 0 0.065"/><geometry><box size="0.12 0.025 0.02"/></geometry></collision>
  </link>
</robot>
