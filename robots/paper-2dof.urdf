<?xml version="1.0"?>
<!--
  The 2-DOF direct-drive arm of the paper's Section 6 (Zavala-Río et al., 2015), as a URDF.

  Two links in the vertical x-z plane, turning about y, hanging straight down at q = 0. The
  paper identifies seven parameters, not masses and lengths; these bodies are one choice that
  gives exactly θ = (2.351, 0.084, 0.102, 2.288, 0.175, 38.465, 1.825) with g = 9.81 m/s²:
  m2 = 1 kg and lc1 = 0.5 m are chosen, and the rest follows:
    lc2 = θ7 / (m2 g),  l1 = θ2 / (m2 lc2),  m1 = (θ6 / g − m2 l1) / lc1,
    I2 = θ3 − m2 lc2²,  I1 = θ1 − θ3 − m2 l1² − m1 lc1²  (about the centre of mass),
  and the viscous friction θ4, θ5 is each joint's damping. The effort limits are the drives'
  T1 = 150 N·m and T2 = 15 N·m. The tests check that this model equals TwoLinkArm::paper() to
  1e-12 in g, H, C and Yθ. Licence: the same as torqueloop's (MIT OR Apache-2.0).
-->
<robot name="paper-2dof">
  <link name="base"/>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="6.9389404270174415"/>
      <inertia ixx="0.31038666570576345" ixy="0" ixz="0" iyy="0.31038666570576345" iyz="0" izz="0.31038666570576345"/>
    </inertial>
  </link>
  <link name="forearm">
    <inertial>
      <origin xyz="0 0 -0.1860346585117227" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.06739110583242672" ixy="0" ixz="0" iyy="0.06739110583242672" iyz="0" izz="0.06739110583242672"/>
    </inertial>
  </link>
  <joint name="shoulder" type="continuous">
    <parent link="base"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="150" velocity="10"/>
    <dynamics damping="2.288"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0 0 -0.45152876712328777" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="15" velocity="10"/>
    <dynamics damping="0.175"/>
  </joint>
</robot>
