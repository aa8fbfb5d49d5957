<?xml version="1.0" encoding="utf-8"?>
<?xml-stylesheet type="text/xsl" href="urdf_view.xsl"?>
<!DOCTYPE robot SYSTEM "urdf.dtd">
<!-- This URDF was automatically created by SolidWorks to URDF Exporter! Originally created by Stephen Brawner (brawner@gmail.com) 
     Commit Version: 1.6.0-4-g7f85cfe  Build Version: 1.6.7995.38578
     For more information, please see http://wiki.ros.org/sw_urdf_exporter -->
<robot
  name="arm5">
  <?sw2urdf exported="2021-11-03T14:22:05" units="meter"?>
  <link
    name="base_link">
    <inertial>
      <origin
        xyz="-0.0016815 0.00012541 0.037395"
        rpy="0 0 0" />
      <mass
        value="0.61257" />
      <inertia
        ixx="0.00072561"
        ixy="-1.5012E-07"
        ixz="1.8313E-06"
        iyy="0.00073003"
        iyz="3.9624E-08"
        izz="0.0011468" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm5/meshes/base_link.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.79216 0.81961 0.93333 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm5/meshes/base_link.STL" />
      </geometry>
    </collision>
  </link>
  <link
    name="Link1">
    <visual>
      <geometry>
        <mesh
          filename="package://arm5/meshes/Link1.STL" />
      </geometry>
    </visual>
  </link>
  <joint
    name="Joint1"
    type="revolute">
    <origin
      xyz="0 0 0.0745"
      rpy="0 0 0" />
    <parent
      link="base_link" />
    <child
      link="Link1" />
    <axis
      xyz="0 0 -1" />
    <limit
      lower="-3.1416"
      upper="3.1416"
      effort="10"
      velocity="3" />
  </joint>
  <link
    name="Link2">
    <visual>
      <geometry>
        <mesh
          filename="package://arm5/meshes/Link2.STL" />
      </geometry>
    </visual>
  </link>
  <joint
    name="Joint2"
    type="revolute">
    <origin
      xyz="0.0175 0 0.0455"
      rpy="1.5708 0 -3.1416" />
    <parent
      link="Link1" />
    <child
      link="Link2" />
    <axis
      xyz="0 0 1" />
    <limit
      lower="-1.7453"
      upper="1.7453"
      effort="10"
      velocity="3" />
  </joint>
  <link
    name="Link3">
    <visual>
      <geometry>
        <mesh
          filename="package://arm5/meshes/Link3.STL" />
      </geometry>
    </visual>
  </link>
  <joint
    name="Joint3"
    type="revolute">
    <origin
      xyz="0 0.2 0"
      rpy="0 0 -1.5708" />
    <parent
      link="Link2" />
    <child
      link="Link3" />
    <axis
      xyz="0 0 1" />
    <limit
      lower="-2.0944"
      upper="2.0944"
      effort="10"
      velocity="3" />
  </joint>
  <link
    name="Link4">
    <visual>
      <geometry>
        <mesh
          filename="package://arm5/meshes/Link4.STL" />
      </geometry>
    </visual>
  </link>
  <joint
    name="Joint4"
    type="revolute">
    <origin
      xyz="0.1585 0 -0.0005"
      rpy="-1.5708 0 -1.5708" />
    <parent
      link="Link3" />
    <child
      link="Link4" />
    <axis
      xyz="0 0 -1" />
    <limit
      lower="-3.1416"
      upper="3.1416"
      effort="5"
      velocity="3" />
  </joint>
  <link
    name="Link5">
    <visual>
      <geometry>
        <mesh
          filename="package://arm5/meshes/Link5.STL" />
      </geometry>
    </visual>
  </link>
  <joint
    name="Joint5"
    type="revolute">
    <origin
      xyz="0 0 0.0785"
      rpy="1.5708 -1.5708 0" />
    <parent
      link="Link4" />
    <child
      link="Link5" />
    <axis
      xyz="0 0 1" />
    <limit
      lower="-1.9199"
      upper="1.9199"
      effort="5"
      velocity="3" />
  </joint>
  <link
    name="gripper_base" />
  <joint
    name="Link5_gripper"
    type="fixed">
    <origin
      xyz="0.0525 0 0"
      rpy="0 1.5708 0" />
    <parent
      link="Link5" />
    <child
      link="gripper_base" />
    <axis
      xyz="0 0 0" />
  </joint>
</robot>
