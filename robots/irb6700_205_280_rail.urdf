<?xml version="1.0"?>
<!-- ABB IRB 6700-205/2.80 with a spray gun on a 1.6 m linear rail (the rail axis is x, towards
     the part), primitive geometry. Dimensions, joint limits and speeds: see robots/README.md.
     Lengths in metres, angles in radians, speeds in rad/s (m/s for the rail). The arm is
     irb6700_205_280.urdf unchanged, its base_link carried by the rail. -->
<robot name="irb6700_205_280_spray_rail">
  <!-- Keep fixed links (the gun TCP) as bodies when MuJoCo loads this file. -->
  <mujoco>
    <compiler discardvisual="false" fusestatic="false" balanceinertia="true"/>
  </mujoco>

  <link name="rail">
    <inertial><origin xyz="0 0 -0.05"/><mass value="800"/><inertia ixx="80" iyy="300" izz="300" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="-0.2 0 -0.05"/><geometry><box size="2.6 0.8 0.1"/></geometry></collision>
  </link>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.2"/><mass value="400"/><inertia ixx="40" iyy="40" izz="40" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.45" length="0.4"/></geometry></collision>
  </link>
  <link name="link_1">
    <inertial><origin xyz="0.1 0 -0.2"/><mass value="300"/><inertia ixx="30" iyy="30" izz="30" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.1 0 -0.2"/><geometry><box size="0.7 0.6 0.35"/></geometry></collision>
  </link>
  <link name="link_2">
    <inertial><origin xyz="0 0 0.64"/><mass value="150"/><inertia ixx="25" iyy="25" izz="3" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.64"/><geometry><box size="0.25 0.3 1.5"/></geometry></collision>
  </link>
  <link name="link_3">
    <inertial><origin xyz="0.15 0 0.1"/><mass value="100"/><inertia ixx="5" iyy="5" izz="5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.15 0 0.1"/><geometry><box size="0.5 0.35 0.4"/></geometry></collision>
  </link>
  <link name="link_4">
    <inertial><origin xyz="0.6 0 0"/><mass value="60"/><inertia ixx="1" iyy="8" izz="8" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.6 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.12" length="0.9"/></geometry></collision>
  </link>
  <link name="link_5">
    <inertial><origin xyz="0.05 0 0"/><mass value="15"/><inertia ixx="0.2" iyy="0.2" izz="0.2" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="0.12"/></geometry></collision>
  </link>
  <link name="link_6">
    <inertial><origin xyz="0.02 0 0"/><mass value="3"/><inertia ixx="0.02" iyy="0.02" izz="0.02" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.015 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.1" length="0.03"/></geometry></collision>
  </link>
  <!-- Spray gun: a body from the flange to the nozzle, 0.35 m along the flange's x axis. -->
  <link name="gun">
    <inertial><origin xyz="0.15 0 0"/><mass value="4"/><inertia ixx="0.01" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.17 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.05" length="0.3"/></geometry></collision>
  </link>
  <!-- The nozzle TCP: x is the spray axis. -->
  <link name="nozzle"/>

  <joint name="rail_x" type="prismatic">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="rail"/><child link="base_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0" upper="0.6" velocity="1.0" effort="20000"/>
  </joint>
  <joint name="joint_1" type="revolute">
    <origin xyz="0 0 0.78" rpy="0 0 0"/>
    <parent link="base_link"/><child link="link_1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.7453292519943295" effort="10000"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin xyz="0.32 0 0" rpy="0 0 0"/>
    <parent link="link_1"/><child link="link_2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.1344640137963142" upper="1.4835298641951802" velocity="1.5707963267948966" effort="10000"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <origin xyz="0 0 1.28" rpy="0 0 0"/>
    <parent link="link_2"/><child link="link_3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="1.2217304763960306" velocity="1.5707963267948966" effort="10000"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <parent link="link_3"/><child link="link_4"/>
    <axis xyz="1 0 0"/>
    <limit lower="-5.235987755982989" upper="5.235987755982989" velocity="2.9670597283903604" effort="10000"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <origin xyz="1.1825 0 0" rpy="0 0 0"/>
    <parent link="link_4"/><child link="link_5"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.2689280275926285" upper="2.2689280275926285" velocity="2.0943951023931953" effort="10000"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <parent link="link_5"/><child link="link_6"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.3161255787892263" effort="10000"/>
  </joint>
  <joint name="flange_gun" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="link_6"/><child link="gun"/>
  </joint>
  <joint name="gun_nozzle" type="fixed">
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <parent link="gun"/><child link="nozzle"/>
  </joint>
</robot>
