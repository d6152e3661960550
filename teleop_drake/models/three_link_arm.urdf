<?xml version="1.0"?>
<!-- A spatial 3-DOF test arm (yaw shoulder, pitch shoulder, pitch elbow) with distributed link
     inertia: it exercises the generic URDF path, non-planar Coriolis terms and gravity.
     Visual geometry: a rod per link and the joint housings; collision: a sphere at the tip
     (what touches the environment), with Drake point-contact properties. -->
<robot name="three_link_arm" xmlns:drake="http://drake.mit.edu">
  <material name="housing"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="rod"><color rgba="0.85 0.85 0.85 1"/></material>
  <material name="tip"><color rgba="0.55 0.55 0.55 1"/></material>
  <link name="base">
    <visual><origin xyz="0 0 -0.03"/><geometry><cylinder radius="0.03" length="0.06"/></geometry>
      <material name="housing"/></visual>
  </link>
  <link name="link1">
    <inertial><origin xyz="0 0 0.05"/><mass value="0.3"/>
      <inertia ixx="3e-4" iyy="3e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.012" length="0.1"/></geometry>
      <material name="rod"/></visual>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.1 0 0"/><mass value="0.15"/>
      <inertia ixx="2e-5" iyy="6e-4" izz="6e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.018" length="0.04"/></geometry><material name="housing"/></visual>
    <visual><origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.009" length="0.2"/></geometry><material name="rod"/></visual>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.09 0 0"/><mass value="0.12"/>
      <inertia ixx="1.5e-5" iyy="4e-4" izz="4e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.014" length="0.035"/></geometry><material name="housing"/></visual>
    <visual><origin xyz="0.09 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.008" length="0.18"/></geometry><material name="rod"/></visual>
  </link>
  <link name="tip">
    <visual><geometry><sphere radius="0.015"/></geometry><material name="tip"/></visual>
    <collision name="tip_collision"><geometry><sphere radius="0.015"/></geometry>
      <drake:proximity_properties>
        <drake:point_contact_stiffness value="2e4"/>
        <drake:hunt_crossley_dissipation value="1.0"/>
        <drake:mu_dynamic value="0.3"/>
        <drake:mu_static value="0.3"/>
      </drake:proximity_properties>
    </collision>
  </link>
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
