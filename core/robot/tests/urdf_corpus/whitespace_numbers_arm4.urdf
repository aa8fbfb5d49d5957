<?xml version="1.0"?>
<!-- Hand-edited: tabs and line breaks inside xyz/rpy values, "+1.", ".5", "5.", "1E-3",
     "-0", several spaces between numbers; attributes in single quotes and out of order. -->
<robot name='palletizer4'>
  <link name='base_link'/>
  <link name='column'/>
  <link name='boom'/>
  <link name='arm'/>
  <link name='wrist'/>
  <link name='suction_cup'/>
  <joint name='column_joint' type='revolute'>
    <axis xyz='0	0	1'/>
    <limit velocity='2.1' effort='800' upper='+3.14' lower='-3.14'/>
    <child link='column'/>
    <parent link='base_link'/>
    <origin rpy='0 0 0' xyz='0	0	.5'/>
  </joint>
  <joint name='boom_joint' type='revolute'>
    <parent link='column'/>
    <child link='boom'/>
    <origin xyz='0.1   0   0.32
                 ' rpy='1.5707963267948966  -0  0'/>
    <axis xyz='0 0 1'/>
    <limit lower='-1.2' upper='1.5' effort='800' velocity='2.1'/>
  </joint>
  <joint name='arm_joint' type='revolute'>
    <parent link='boom'/>
    <child link='arm'/>
    <origin xyz='1.05 0 0' rpy='0 0 -1.5707963267948966'/>
    <axis xyz='0 0 1'/>
    <limit lower='-2.1' upper='2.1' effort='500' velocity='2.1'/>
  </joint>
  <joint name='wrist_joint' type='revolute'>
    <parent link='arm'/>
    <child link='wrist'/>
    <origin xyz='1.1E0 0 0' rpy='-1.5707963267948966 0 0.'/>
    <axis xyz='0 0 1'/>
    <limit lower='-6.' upper='6.' effort='120' velocity='5.2'/>
  </joint>
  <joint name='cup_joint' type='fixed'>
    <parent link='wrist'/>
    <child link='suction_cup'/>
    <origin xyz='0 0 -1E-3' rpy='0 3.141592653589793 0'/>
  </joint>
</robot>
