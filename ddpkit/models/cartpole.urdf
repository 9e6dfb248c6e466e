<?xml version="1.0"?>
<!--
  Cart-pole of docs/problems.md (the cart-pole swing-up).

  State x = [p, theta, v, omega]; theta = 0 is the pole upright.
  * cart_joint: prismatic along +x (world -> cart), cart mass M = 1 kg.
  * pole_joint: revolute about +y (cart -> pole). A rotation theta about +y maps
    the pole's +z axis to (sin(theta), 0, cos(theta)), so the tip is at
    (p + sin(theta), 0, cos(theta)); a positive cart force u makes theta decrease.
  * pole: massless rod of length l = 1 m with a point mass m = 0.1 kg at the tip
    (inertial origin at z = 1, zero rotational inertia).
  No damping, no friction, wide limits. Gravity is Pinocchio's default (0, 0, -9.81).
-->
<robot name="cartpole">
  <material name="rail_grey">
    <color rgba="0.55 0.55 0.55 1.0"/>
  </material>
  <material name="cart_blue">
    <color rgba="0.15 0.35 0.80 1.0"/>
  </material>
  <material name="rod_dark">
    <color rgba="0.20 0.20 0.20 1.0"/>
  </material>
  <material name="tip_red">
    <color rgba="0.85 0.15 0.15 1.0"/>
  </material>

  <!-- Fixed world / base link carrying the rail. -->
  <link name="base">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="10.0 0.02 0.02"/>
      </geometry>
      <material name="rail_grey"/>
    </visual>
  </link>

  <joint name="cart_joint" type="prismatic">
    <parent link="base"/>
    <child link="cart"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1000" upper="1000" effort="1000" velocity="1000"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <link name="cart">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <!-- Irrelevant for a prismatic joint (only the mass enters); kept physical. -->
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.30 0.15 0.10"/>
      </geometry>
      <material name="cart_blue"/>
    </visual>
  </link>

  <joint name="pole_joint" type="revolute">
    <parent link="cart"/>
    <child link="pole"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1000" upper="1000" effort="1000" velocity="1000"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <link name="pole">
    <!-- Point mass at the tip of a massless 1 m rod. -->
    <inertial>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.01" length="1.0"/>
      </geometry>
      <material name="rod_dark"/>
    </visual>
    <visual>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.05"/>
      </geometry>
      <material name="tip_red"/>
    </visual>
  </link>
</robot>
