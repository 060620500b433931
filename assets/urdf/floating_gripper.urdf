<?xml version="1.0"?>
<!-- The demonstrator's parallel gripper, shaped and sized like the Franka hand.
     Root frame "palm" = the Panda hand frame: +z approach (palm -> fingertips), +y finger-closing axis.
     Two fingers on prismatic joints along +-y, 0..0.04 m each (0..0.08 m opening).
     Link "tcp" is the tool-centre point between the fingertip pads, 0.105 m along +z (as panda_grasptarget). -->
<robot name="floating_gripper">
  <material name="gripper_white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="gripper_dark"><color rgba="0.20 0.20 0.22 1"/></material>

  <link name="palm">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.003"/>
    </inertial>
    <visual><origin xyz="0 0 0.029"/><geometry><box size="0.06 0.20 0.058"/></geometry><material name="gripper_white"/></visual>
    <collision><origin xyz="0 0 0.029"/><geometry><box size="0.06 0.20 0.058"/></geometry></collision>
    <!-- wrist flange -->
    <visual><origin xyz="0 0 -0.02"/><geometry><cylinder radius="0.035" length="0.04"/></geometry><material name="gripper_dark"/></visual>
    <collision><origin xyz="0 0 -0.02"/><geometry><cylinder radius="0.035" length="0.04"/></geometry></collision>
  </link>

  <joint name="finger_joint_left" type="prismatic">
    <parent link="palm"/>
    <child link="finger_left"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <link name="finger_left">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial>
      <origin xyz="0 0.009 0.027" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/>
    </inertial>
    <visual><origin xyz="0 0.009 0.027"/><geometry><box size="0.02 0.018 0.054"/></geometry><material name="gripper_dark"/></visual>
    <collision><origin xyz="0 0.009 0.027"/><geometry><box size="0.02 0.018 0.054"/></geometry></collision>
  </link>

  <joint name="finger_joint_right" type="prismatic">
    <parent link="palm"/>
    <child link="finger_right"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <link name="finger_right">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial>
      <origin xyz="0 -0.009 0.027" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/>
    </inertial>
    <visual><origin xyz="0 -0.009 0.027"/><geometry><box size="0.02 0.018 0.054"/></geometry><material name="gripper_dark"/></visual>
    <collision><origin xyz="0 -0.009 0.027"/><geometry><box size="0.02 0.018 0.054"/></geometry></collision>
  </link>

  <joint name="tcp_joint" type="fixed">
    <parent link="palm"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.105" rpy="0 0 0"/>
  </joint>
  <link name="tcp">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000001" iyz="0" izz="0.000001"/>
    </inertial>
  </link>
</robot>
