<?xml version="1.0"?>
<!-- A push button: base 0.12 x 0.12 x 0.03 with a cap (cylinder r 2.5 cm) whose top stands 1.4 cm above it.
     Frame: footprint centre on the floor. The cap slides down (prismatic "button_joint" along -z, 0 = up ..
     0.012 m = pressed). It latches where it is pushed: the joint's friction (3 N) is far above the cap's weight
     (0.2 N), there is no spring; damping 20 N s/m. A Panda (70 N) presses it easily. -->
<robot name="button">
  <material name="button_base"><color rgba="0.25 0.25 0.28 1"/></material>
  <material name="button_ring"><color rgba="0.90 0.90 0.90 1"/></material>
  <material name="button_cap"><color rgba="0.85 0.10 0.10 1"/></material>

  <link name="base">
    <inertial><origin xyz="0 0 0.01526"/><mass value="0.6"/><inertia ixx="7.577e-04" ixy="0" ixz="0" iyy="7.577e-04" iyz="0" izz="1.422e-03"/></inertial>
    <visual><origin xyz="0 0 0.015"/><geometry><box size="0.12 0.12 0.03"/></geometry><material name="button_base"/></visual>
    <collision><origin xyz="0 0 0.015"/><geometry><box size="0.12 0.12 0.03"/></geometry></collision>
    <visual><origin xyz="0 0 0.031"/><geometry><cylinder radius="0.034" length="0.002"/></geometry><material name="button_ring"/></visual>
    <collision><origin xyz="0 0 0.031"/><geometry><cylinder radius="0.034" length="0.002"/></geometry></collision>
  </link>

  <joint name="button_joint" type="prismatic">
    <parent link="base"/>
    <child link="button"/>
    <origin xyz="0 0 0.024" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0.0" upper="0.012" effort="50.0" velocity="2.0"/>
    <dynamics damping="20.0" friction="3.0"/>
  </joint>

  <link name="button">
    <contact><lateral_friction value="0.8"/></contact>
    <inertial><origin xyz="0 0 0.01"/><mass value="0.02"/><inertia ixx="3.792e-06" ixy="0" ixz="0" iyy="3.792e-06" iyz="0" izz="6.250e-06"/></inertial>
    <visual><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.025" length="0.02"/></geometry><material name="button_cap"/></visual>
    <collision><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.025" length="0.02"/></geometry></collision>
  </link>
</robot>
