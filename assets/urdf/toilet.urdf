<?xml version="1.0"?>
<!-- Toy-sized toilet: bowl 0.26 deep (x) x 0.22 wide on a pedestal, 0.16 high, tank at the back up to 0.35 m.
     Frame: footprint centre on the floor; the front faces -x. The seat (a 0.26 x 0.22 ring, 1.5 cm thick) hinges
     at the back of the bowl (revolute "seat_joint" about +y at x=+0.10, z=0.16: 0 = down .. 1.70 rad = 97 deg,
     where it leans back towards the tank). The lift tab (link "seat_handle", 3 x 7 cm, 1.2 cm thick) sticks
     out 3 cm in front of the seat. -->
<robot name="toilet">
  <material name="porcelain"><color rgba="0.93 0.94 0.97 1"/></material>
  <material name="tank_lid"><color rgba="0.80 0.82 0.88 1"/></material>
  <material name="seat"><color rgba="0.20 0.55 0.35 1"/></material>
  <material name="seat_tab"><color rgba="0.85 0.20 0.20 1"/></material>

  <link name="toilet">
    <inertial><origin xyz="0.05906 0 0.1475"/><mass value="6.0"/><inertia ixx="7.050e-02" ixy="0" ixz="0" iyy="1.171e-01" iyz="0" izz="8.822e-02"/></inertial>
    <visual><origin xyz="-0.01 0 0.05"/><geometry><box size="0.18 0.14 0.1"/></geometry><material name="porcelain"/></visual>
    <collision><origin xyz="-0.01 0 0.05"/><geometry><box size="0.18 0.14 0.1"/></geometry></collision>
    <visual><origin xyz="-0.02 0 0.13"/><geometry><box size="0.26 0.22 0.06"/></geometry><material name="porcelain"/></visual>
    <collision><origin xyz="-0.02 0 0.13"/><geometry><box size="0.26 0.22 0.06"/></geometry></collision>
    <visual><origin xyz="0.18 0 0.25"/><geometry><box size="0.07 0.24 0.18"/></geometry><material name="porcelain"/></visual>
    <collision><origin xyz="0.18 0 0.25"/><geometry><box size="0.07 0.24 0.18"/></geometry></collision>
    <visual><origin xyz="0.18 0 0.346"/><geometry><box size="0.08 0.25 0.012"/></geometry><material name="tank_lid"/></visual>
    <collision><origin xyz="0.18 0 0.346"/><geometry><box size="0.08 0.25 0.012"/></geometry></collision>
    <visual><origin xyz="0.125 0 0.08"/><geometry><box size="0.04 0.12 0.16"/></geometry><material name="porcelain"/></visual>
    <collision><origin xyz="0.125 0 0.08"/><geometry><box size="0.04 0.12 0.16"/></geometry></collision>
  </link>

  <joint name="seat_joint" type="revolute">
    <parent link="toilet"/>
    <child link="seat"/>
    <origin xyz="0.10 0 0.16" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="1.7" effort="5.0" velocity="2.0"/>
    <dynamics damping="0.05" friction="0.03"/>
  </joint>

  <link name="seat">
    <inertial><origin xyz="-0.13 0 0.0075"/><mass value="0.35"/><inertia ixx="1.919e-03" ixy="0" ixz="0" iyy="2.597e-03" iyz="0" izz="4.503e-03"/></inertial>
    <visual><origin xyz="-0.025 0 0.0075"/><geometry><box size="0.05 0.22 0.015"/></geometry><material name="seat"/></visual>
    <collision><origin xyz="-0.025 0 0.0075"/><geometry><box size="0.05 0.22 0.015"/></geometry></collision>
    <visual><origin xyz="-0.235 0 0.0075"/><geometry><box size="0.05 0.22 0.015"/></geometry><material name="seat"/></visual>
    <collision><origin xyz="-0.235 0 0.0075"/><geometry><box size="0.05 0.22 0.015"/></geometry></collision>
    <visual><origin xyz="-0.13 0.085 0.0075"/><geometry><box size="0.16 0.05 0.015"/></geometry><material name="seat"/></visual>
    <collision><origin xyz="-0.13 0.085 0.0075"/><geometry><box size="0.16 0.05 0.015"/></geometry></collision>
    <visual><origin xyz="-0.13 -0.085 0.0075"/><geometry><box size="0.16 0.05 0.015"/></geometry><material name="seat"/></visual>
    <collision><origin xyz="-0.13 -0.085 0.0075"/><geometry><box size="0.16 0.05 0.015"/></geometry></collision>
  </link>

  <joint name="seat_handle_joint" type="fixed">
    <parent link="seat"/>
    <child link="seat_handle"/>
    <origin xyz="-0.275 0 0.006" rpy="0 0 0"/>
  </joint>

  <link name="seat_handle">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="8.407e-06" ixy="0" ixz="0" iyy="1.740e-06" iyz="0" izz="9.667e-06"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><box size="0.03 0.07 0.012"/></geometry><material name="seat_tab"/></visual>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.03 0.07 0.012"/></geometry></collision>
  </link>
</robot>
