<?xml version="1.0"?>
<!-- The nfs_ros frames alone (no xacro), for robot_state_publisher on a bench or as a template:
     the same tree as nfs_ros.urdf.xacro with the turntable at base_link's origin, boresight 0. -->
<robot name="nfs_north_finder">
  <link name="base_link"/>
  <link name="nfs_turntable_base"/>
  <joint name="nfs_turntable_mount" type="fixed">
    <parent link="base_link"/>
    <child link="nfs_turntable_base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="nfs_platform"/>
  <joint name="nfs_turntable_joint" type="continuous">
    <parent link="nfs_turntable_base"/>
    <child link="nfs_platform"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="nfs_gyro"/>
  <joint name="nfs_gyro_mount" type="fixed">
    <parent link="nfs_platform"/>
    <child link="nfs_gyro"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
