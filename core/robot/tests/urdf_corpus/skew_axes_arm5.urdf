<?xml version="1.0" encoding="utf-8"?>
<!-- Axes not along z: "0 1 1" (length sqrt 2, not normalised), a normalised diagonal,
     a negative axis, an axis with length 3, and one joint with no <axis> at all
     (URDF default: 1 0 0). Origins with general rpy. -->
<robot name="skew5">
  <link name="mount"/>
  <link name="base_link"/>
  <joint name="mount_joint" type="fixed">
    <parent link="mount"/>
    <child link="base_link"/>
    <origin xyz="0.05 0.02 0.3" rpy="0.1 -0.05 0.4"/>
  </joint>
  <link name="l1"/>
  <link name="l2"/>
  <link name="l3"/>
  <link name="l4"/>
  <link name="l5"/>
  <link name="ee"/>
  <joint name="q1" type="revolute">
    <parent link="base_link"/>
    <child link="l1"/>
    <origin xyz="0 0 0.12" rpy="0 0 0.3"/>
    <axis xyz="0 1 1"/>
    <limit lower="-2.5" upper="2.5" effort="40" velocity="2.0"/>
  </joint>
  <joint name="q2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0.03 -0.02 0.21" rpy="0.5235987755982988 0.2 -0.7"/>
    <axis xyz="0.7071067811865476 0 0.7071067811865476"/>
    <limit lower="-2.0" upper="2.0" effort="40" velocity="2.0"/>
  </joint>
  <joint name="q3" type="revolute">
    <parent link="l2"/>
    <child link="l3"/>
    <origin xyz="0.25 0.0 0.0" rpy="-0.3 1.2 0.15"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="2.6" effort="30" velocity="2.5"/>
  </joint>
  <joint name="q4" type="revolute">
    <parent link="l3"/>
    <child link="l4"/>
    <origin xyz="0.18 0.04 -0.01" rpy="1.5707963267948966 0 0.25"/>
    <limit lower="-3.0" upper="3.0" effort="15" velocity="3.0"/>
  </joint>
  <joint name="q5" type="revolute">
    <parent link="l4"/>
    <child link="l5"/>
    <origin xyz="0.0 0.09 0.02" rpy="0 -0.45 2.1"/>
    <axis xyz="1 2 -2"/>
    <limit lower="-3.0" upper="3.0" effort="10" velocity="3.0"/>
  </joint>
  <joint name="l5_ee" type="fixed">
    <parent link="l5"/>
    <child link="ee"/>
    <origin xyz="0.02 -0.01 0.11" rpy="0.35 0.0 -1.0"/>
  </joint>
</robot>
