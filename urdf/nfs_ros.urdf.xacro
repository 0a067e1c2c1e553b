<?xml version="1.0"?>
<!--
  nfs_ros frames for a robot description (include it in your robot's xacro):

    <xacro:include filename="$(find nfs_ros)/urdf/nfs_ros.urdf.xacro"/>
    <xacro:nfs_north_finder parent="base_link">
      <origin xyz="0.10 0.0 0.25" rpy="0 0 0"/>
    </xacro:nfs_north_finder>

  base_link -> nfs_turntable_base  fixed: where the turntable sits on the vehicle. Its yaw is the
                                   boresight: rpy yaw = boresight_offset_deg in rad (the vehicle
                                   axis's azimuth minus the sensitive axis's at theta = 0), so keep
                                   the two the same.
  nfs_turntable_base -> nfs_platform  continuous joint nfs_turntable_joint about +z: the angle
                                   theta of turntable/joint_states (rad, counter-clockwise seen from
                                   above, 0 at the encoder's home).
  nfs_platform -> nfs_gyro         fixed, identity: the gyro's sensitive axis is the platform's x.
  The inclinometer reports in nfs_platform. Frame names are the drivers' frame_id defaults and the
  turntable's joint_name default; change both together. robot_state_publisher reads
  `joint_states`: remap it to turntable/joint_states (see docs/frames.md).
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="nfs_north_finder" params="parent *origin">
    <link name="nfs_turntable_base"/>
    <joint name="nfs_turntable_mount" type="fixed">
      <parent link="${parent}"/>
      <child link="nfs_turntable_base"/>
      <xacro:insert_block name="origin"/>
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
  </xacro:macro>
</robot>
