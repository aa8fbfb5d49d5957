<?xml version="1.0" encoding="utf-8"?>
<!-- Extension elements from several tools, namespaced attributes, a link and a joint
     with the same name ("elbow"), and URDF 1.0's version attribute on <robot>. -->
<robot name="planar3" version="1.0"
       xmlns:xacro="http://www.ros.org/wiki/xacro"
       xmlns:drake="http://drake.mit.edu"
       xmlns:sdf="http://sdformat.org/schemas/root.xsd">
  <mujoco>
    <compiler meshdir="../meshes/" balanceinertia="true" discardvisual="false" fusestatic="false"/>
    <option timestep="0.002" integrator="implicitfast"/>
  </mujoco>
  <material name="orange">
    <color rgba="1.0 0.423529411765 0.0392156862745 1.0"/>
  </material>
  <link name="base_link" drake:note="welded to world in the scene file">
    <visual name="base_visual">
      <geometry>
        <mesh filename="package://planar3_description/meshes/base.obj"/>
      </geometry>
      <material name="orange"/>
    </visual>
    <visual name="base_plate">
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <geometry>
        <box size="0.2 0.2 0.01"/>
      </geometry>
    </visual>
    <collision name="base_collision">
      <geometry>
        <box size="0.2 0.2 0.05"/>
      </geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="5e7"/>
        <drake:mu_dynamic value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="shoulder">
    <collision>
      <origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.03" length="0.3"/>
      </geometry>
    </collision>
  </link>
  <link name="elbow">
    <collision>
      <origin xyz="0.125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.025" length="0.25"/>
      </geometry>
    </collision>
  </link>
  <link name="wrist"/>
  <link name="fingertip"/>
  <joint name="shoulder" type="revolute" drake:rotor_inertia="1.5e-4">
    <parent link="base_link"/>
    <child link="shoulder"/>
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="12" velocity="4"/>
    <drake:gear_ratio value="50"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="shoulder"/>
    <child link="elbow"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="8" velocity="4"/>
  </joint>
  <joint name="wrist" type="revolute">
    <parent link="elbow"/>
    <child link="wrist"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="4" velocity="6"/>
  </joint>
  <joint name="wrist-fingertip" type="fixed">
    <parent link="wrist"/>
    <child link="fingertip"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/>
  </joint>
  <drake:collision_filter_group name="arm_group">
    <drake:member link="shoulder"/>
    <drake:member link="elbow"/>
    <drake:ignored_collision_filter_group name="arm_group"/>
  </drake:collision_filter_group>
  <sensor name="wrist_camera" type="camera" update_rate="30">
    <parent link="wrist"/>
    <origin xyz="0.02 0 0.03" rpy="0 0 0"/>
    <camera>
      <image width="640" height="480" hfov="1.5708" format="RGB8" near="0.01" far="50.0"/>
    </camera>
  </sensor>
  <sdf:frame name="tcp_offset" attached_to="fingertip"/>
  <xacro:property name="leftover_property" value="0.1"/>
</robot>
