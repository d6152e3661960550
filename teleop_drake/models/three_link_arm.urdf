<?xml version="1.0"?>
<!-- A spatial 3-DOF test arm (yaw shoulder, pitch shoulder, pitch elbow) with distributed link
     inertia: it exercises the generic URDF path, non-planar Coriolis terms and gravity. -->
<robot name="three_link_arm">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0 0 0.05"/><mass value="0.3"/>
      <inertia ixx="3e-4" iyy="3e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.1 0 0"/><mass value="0.15"/>
      <inertia ixx="2e-5" iyy="6e-4" izz="6e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.09 0 0"/><mass value="0.12"/>
      <inertia ixx="1.5e-5" iyy="4e-4" izz="4e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="world_weld" type="fixed"><parent link="world"/><child link="base"/></joint>
  <joint name="yaw" type="continuous"><parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="shoulder" type="continuous"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 -1 0"/></joint>
  <joint name="elbow" type="continuous"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 -1 0"/></joint>
  <joint name="tip_weld" type="fixed"><parent link="link3"/><child link="tip"/>
    <origin xyz="0.18 0 0"/></joint>
</robot>
