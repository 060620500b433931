<?xml version="1.0"?>
<!-- Toy figure built of blocks, 9 cm tall: two legs (1.6 x 1.4 x 2.5 cm, blue), a torso (2.8 deep along x,
     4 wide along y, 4 high; yellow) that the fingers close on across x, two arms (1.2 x 1.2 x 3.5 cm)
     beside it along y, and a 2.6 cm head. Frame at the torso centre (also its centre of mass,
     approximately); the feet are at z = -0.045. 60 g. -->
<robot name="toy">
  <material name="toy_yellow"><color rgba="0.95 0.80 0.10 1"/></material>
  <material name="toy_blue"><color rgba="0.15 0.30 0.85 1"/></material>
  <material name="toy_skin"><color rgba="0.98 0.72 0.60 1"/></material>
  <link name="toy">
    <contact><lateral_friction value="0.9"/><rolling_friction value="0.0001"/><spinning_friction value="0.001"/></contact>
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="0.000045" ixy="0" ixz="0" iyy="0.000040" iyz="0" izz="0.000015"/>
    </inertial>
    <visual><geometry><box size="0.028 0.04 0.04"/></geometry><material name="toy_yellow"/></visual>
    <collision><geometry><box size="0.028 0.04 0.04"/></geometry></collision>
    <visual><origin xyz="0 0.011 -0.0325"/><geometry><box size="0.016 0.014 0.025"/></geometry><material name="toy_blue"/></visual>
    <collision><origin xyz="0 0.011 -0.0325"/><geometry><box size="0.016 0.014 0.025"/></geometry></collision>
    <visual><origin xyz="0 -0.011 -0.0325"/><geometry><box size="0.016 0.014 0.025"/></geometry><material name="toy_blue"/></visual>
    <collision><origin xyz="0 -0.011 -0.0325"/><geometry><box size="0.016 0.014 0.025"/></geometry></collision>
    <visual><origin xyz="0 0.027 0.0025"/><geometry><box size="0.012 0.012 0.035"/></geometry><material name="toy_yellow"/></visual>
    <collision><origin xyz="0 0.027 0.0025"/><geometry><box size="0.012 0.012 0.035"/></geometry></collision>
    <visual><origin xyz="0 -0.027 0.0025"/><geometry><box size="0.012 0.012 0.035"/></geometry><material name="toy_yellow"/></visual>
    <collision><origin xyz="0 -0.027 0.0025"/><geometry><box size="0.012 0.012 0.035"/></geometry></collision>
    <visual><origin xyz="0 0 0.033"/><geometry><box size="0.026 0.026 0.026"/></geometry><material name="toy_skin"/></visual>
    <collision><origin xyz="0 0 0.033"/><geometry><box size="0.026 0.026 0.026"/></geometry></collision>
  </link>
</robot>
