<?xml version="1.0"?>
<!-- A planar 4-link test arm (pitch joints, 0.1 m links of 0.05 kg) with URDF effort / velocity
     limits: the hardware path with n = 4 joints (hardware/PROTOCOL.md allows n <= 4). -->
<robot name="four_link_arm">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.05"/>
      <inertia ixx="1e-6" iyy="5e-5" izz="5e-5" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.05"/>
      <inertia ixx="1e-6" iyy="5e-5" izz="5e-5" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.05"/>
      <inertia ixx="1e-6" iyy="5e-5" izz="5e-5" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link4">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.05"/>
      <inertia ixx="1e-6" iyy="5e-5" izz="5e-5" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="world_weld" type="fixed"><parent link="world"/><child link="base"/></joint>
  <joint name="joint1" type="revolute"><parent link="base"/><child link="link1"/>
    <axis xyz="0 -1 0"/><limit lower="-3.1" upper="3.1" effort="1.0" velocity="7.5"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 -1 0"/><limit lower="-3.1" upper="3.1" effort="0.5" velocity="7.5"/></joint>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 -1 0"/><limit lower="-3.1" upper="3.1" effort="0.5" velocity="7.5"/></joint>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 -1 0"/><limit lower="-3.1" upper="3.1" effort="0.5" velocity="7.5"/></joint>
  <joint name="tip_weld" type="fixed"><parent link="link4"/><child link="tip"/>
    <origin xyz="0.1 0 0"/></joint>
</robot>
