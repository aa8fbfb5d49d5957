<?xml version="1.0" encoding="UTF-8"?>
<!-- SCARA exported on Windows: UTF-8 with byte order mark, CRLF line ends. -->
<!-- Öffnungswinkel / 作業範囲: non-ASCII text in a comment. -->
<robot name="scara4">
  <link name="base_link">
    <visual>
      <geometry>
        <mesh filename="file:///C:/Users/cell3/scara4/meshes/base_link.STL" scale="0.001 0.001 0.001"/>
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.09" length="0.2"/>
      </geometry>
    </collision>
  </link>
  <link name="link_1">
    <visual>
      <geometry>
        <mesh filename="file:///opt/scara4/meshes/link_1.stl"/>
      </geometry>
    </visual>
  </link>
  <link name="link_2">
    <visual>
      <geometry>
        <mesh filename="meshes/link_2.stl"/>
      </geometry>
    </visual>
  </link>
  <link name="quill"/>
  <link name="flange"/>
  <link name="tcp"/>
  <joint name="j1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.387" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="30" velocity="6.98"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.325 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5307" upper="2.5307" effort="20" velocity="10.47"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="link_2"/>
    <child link="quill"/>
    <origin xyz="0.275 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.2" effort="150" velocity="1.1"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="quill"/>
    <child link="flange"/>
    <origin xyz="0 0 -0.0385" rpy="3.14159265359 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="5" velocity="37.7"/>
  </joint>
  <joint name="flange_tcp" type="fixed">
    <parent link="flange"/>
    <child link="tcp"/>
    <origin xyz="0.02 0 0.065" rpy="0 0 0"/>
  </joint>
</robot>
