<?xml version="1.0"?>
<!-- Franka Emika Panda: kinematics, Franka's collision meshes, coarse visuals.
     Joint origins: Franka's published modified-DH table (a, d, alpha), converted as
     xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0), axis z.
     Link frames are the DH frames, which are franka_description's link frames, so
     franka_description's collision meshes (shipped in franka_description/, Apache-2.0,
     see its LICENSE) are used as they are. package://franka_description/ is found
     next to this file (the URDF's directory is on the mesh search path; README,
     "Robots"). Visuals: cylinders. Limits: Franka datasheet. No inertials. -->
<robot name="panda">
  <link name="panda_link0">
    <visual>
      <origin xyz="-0.075 0 0.06" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.03"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/link0.stl"/></geometry>
    </collision>
  </link>
  <link name="panda_link1">
    <visual>
      <origin xyz="0 0 -0.1915" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.283"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/link1.stl"/></geometry>
    </collision>
  </link>
  <link name="panda_link2">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/link2.stl"/></geometry>
    </collision>
  </link>
  <link name="panda_link3">
    <visual>
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/link3.stl"/></geometry>
    </collision>
  </link>
  <link name="panda_link4">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/link4.stl"/></geometry>
    </collision>
  </link>
  <link name="panda_link5">
    <visual>
      <origin xyz="0 0 -0.26" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0.08 -0.13" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.14"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/link5.stl"/></geometry>
    </collision>
  </link>
  <link name="panda_link6">
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.08"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/link6.stl"/></geometry>
    </collision>
  </link>
  <link name="panda_link7">
    <visual>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.14"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.06 0 0.082" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.01"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/link7.stl"/></geometry>
    </collision>
  </link>
  <link name="panda_link8">
  </link>
  <joint name="panda_joint1" type="revolute">
    <origin xyz="0 0.0 0.333" rpy="0 0 0"/>
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <origin xyz="0 0.0 0.0" rpy="-1.5707963267948966 0 0"/>
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <origin xyz="0 -0.316 0.0" rpy="1.5707963267948966 0 0"/>
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <origin xyz="0.0825 0.0 0.0" rpy="1.5707963267948966 0 0"/>
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <origin xyz="-0.0825 0.384 0.0" rpy="-1.5707963267948966 0 0"/>
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <origin xyz="0 0.0 0.0" rpy="1.5707963267948966 0 0"/>
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <origin xyz="0.088 0.0 0.0" rpy="1.5707963267948966 0 0"/>
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint8" type="fixed">
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
  </joint>
  <link name="panda_hand">
    <visual>
      <origin xyz="0 0 0.04" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.1" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.02" length="0.1"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="package://franka_description/meshes/collision/hand.stl"/></geometry>
    </collision>
    <!-- The fingers hang off the chain on prismatic joints, so they are not part of
         the model: this capsule stands for both, at their open position. -->
    <collision>
      <origin xyz="0 0 0.1" rpy="1.5707963267948966 0 0"/>
      <geometry><capsule radius="0.02" length="0.1"/></geometry>
    </collision>
  </link>
  <joint name="panda_hand_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/>
    <parent link="panda_link8"/>
    <child link="panda_hand"/>
  </joint>
  <link name="panda_tcp"/>
  <joint name="panda_tcp_joint" type="fixed">
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
    <parent link="panda_hand"/>
    <child link="panda_tcp"/>
  </joint>
  <link name="panda_leftfinger"/>
  <link name="panda_rightfinger"/>
  <joint name="panda_finger_joint1" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <parent link="panda_hand"/>
    <child link="panda_leftfinger"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <parent link="panda_hand"/>
    <child link="panda_rightfinger"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/>
    <mimic joint="panda_finger_joint1"/>
  </joint>
</robot>
