<?xml version="1.0"?>
<!--
  neatwalk's planar biped, written from the reference robot's figures (SEED-SPEC §7).
  Frame: x forward, y left, z up. All joints turn about -y, so that the reference's signs
  hold: a positive hip angle swings the leg forward, a negative knee angle bends the knee
  (shank backward), a positive ankle angle lifts the toe.
  Each link's frame sits at the joint that carries it; the collision box gives the shape
  and the centre of mass, <mass> the mass (the inertia follows from the box).
  Effort limits are the servo torque limits in N m.
-->
<robot name="neatwalk_biped">
  <link name="torso">
    <!-- 45 kg torso + the reference's 10 kg head, rigidly attached -->
    <inertial><origin xyz="0 0 0"/><mass value="55"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.1 0.1 0.48"/></geometry></collision>
  </link>

  <link name="upper_leg_r">
    <inertial><origin xyz="0 0 -0.21715"/><mass value="7.5"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0 0 -0.21715"/><geometry><box size="0.1 0.05 0.45"/></geometry></collision>
  </link>
  <link name="lower_leg_r">
    <inertial><origin xyz="0 0 -0.21715"/><mass value="3.75"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0 0 -0.21715"/><geometry><box size="0.1 0.05 0.45"/></geometry></collision>
  </link>
  <link name="foot_r">
    <inertial><origin xyz="0.08 0 -0.038"/><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0.08 0 -0.038"/><geometry><box size="0.2 0.05 0.04"/></geometry></collision>
  </link>

  <link name="upper_leg_l">
    <inertial><origin xyz="0 0 -0.21715"/><mass value="7.5"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0 0 -0.21715"/><geometry><box size="0.1 0.05 0.45"/></geometry></collision>
  </link>
  <link name="lower_leg_l">
    <inertial><origin xyz="0 0 -0.21715"/><mass value="3.75"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0 0 -0.21715"/><geometry><box size="0.1 0.05 0.45"/></geometry></collision>
  </link>
  <link name="foot_l">
    <inertial><origin xyz="0.08 0 -0.038"/><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0.08 0 -0.038"/><geometry><box size="0.2 0.05 0.04"/></geometry></collision>
  </link>

  <joint name="hip_r" type="revolute">
    <parent link="torso"/><child link="upper_leg_r"/>
    <origin xyz="0 -0.05 -0.17" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-1.57" upper="1.57" effort="400" velocity="100"/>
  </joint>
  <joint name="knee_r" type="revolute">
    <parent link="upper_leg_r"/><child link="lower_leg_r"/>
    <origin xyz="0 0 -0.41" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-1.57" upper="0.2" effort="200" velocity="100"/>
  </joint>
  <joint name="ankle_r" type="revolute">
    <parent link="lower_leg_r"/><child link="foot_r"/>
    <origin xyz="-0.03 0 -0.43" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-0.7" upper="0.7" effort="100" velocity="100"/>
  </joint>
  <joint name="hip_l" type="revolute">
    <parent link="torso"/><child link="upper_leg_l"/>
    <origin xyz="0 0.05 -0.17" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-1.57" upper="1.57" effort="400" velocity="100"/>
  </joint>
  <joint name="knee_l" type="revolute">
    <parent link="upper_leg_l"/><child link="lower_leg_l"/>
    <origin xyz="0 0 -0.41" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-1.57" upper="0.2" effort="200" velocity="100"/>
  </joint>
  <joint name="ankle_l" type="revolute">
    <parent link="lower_leg_l"/><child link="foot_l"/>
    <origin xyz="-0.03 0 -0.43" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-0.7" upper="0.7" effort="100" velocity="100"/>
  </joint>
</robot>
