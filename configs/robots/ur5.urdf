<?xml version="1.0"?>
<!-- Universal Robots UR5 from its public standard DH parameters
     (d1 = 0.089159, a2 = -0.425, a3 = -0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823,
     alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]). Joint i rotates about z of DH frame i-1;
     the fixed part Tz(d_i) Tx(a_i) Rx(alpha_i) of DH row i is the origin of joint i+1
     (and of tool0 for row 6), so link frame i is DH frame i-1 rotated by q_i.
     Limits: UR public ranges +-2 pi, 3.15 rad/s (pi rounded up as in UR's description);
     acceleration limits are not URDF data: stacks give qdd_max.
     Collision cylinders are a coarse model for the simulator (no public capsule set). -->
<robot name="ur5">
  <link name="base_link"><collision><origin xyz="0 0 0.03" rpy="0 0 0"/><geometry><cylinder radius="0.075" length="0.06"/></geometry></collision></link>
  <link name="shoulder_link"><collision><origin xyz="0 0 0.045" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.09"/></geometry></collision></link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853072" upper="6.2831853072" effort="150" velocity="3.15"/>
  </joint>
  <link name="upper_arm_link"><collision><origin xyz="-0.2125 0 0.136" rpy="0 1.5707963268 0"/><geometry><cylinder radius="0.055" length="0.425"/></geometry></collision></link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0 0.089159" rpy="1.5707963268 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853072" upper="6.2831853072" effort="150" velocity="3.15"/>
  </joint>
  <link name="forearm_link"><collision><origin xyz="-0.196 0 0.017" rpy="0 1.5707963268 0"/><geometry><cylinder radius="0.045" length="0.392"/></geometry></collision></link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853072" upper="6.2831853072" effort="150" velocity="3.15"/>
  </joint>
  <link name="wrist_1_link"><collision><origin xyz="0 0 0.055" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.11"/></geometry></collision></link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="-0.39225 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853072" upper="6.2831853072" effort="28" velocity="3.15"/>
  </joint>
  <link name="wrist_2_link"><collision><origin xyz="0 0 0.047" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.095"/></geometry></collision></link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0 0.10915" rpy="1.5707963268 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853072" upper="6.2831853072" effort="28" velocity="3.15"/>
  </joint>
  <link name="wrist_3_link"><collision><origin xyz="0 0 0.07" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.03"/></geometry></collision></link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="-1.5707963268 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853072" upper="6.2831853072" effort="28" velocity="3.15"/>
  </joint>
  <link name="tool0"/>
  <joint name="wrist_3_tool0" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/>
    <origin xyz="0 0 0.0823" rpy="0 0 0"/>
  </joint>
</robot>
