<?xml version="1.0"?>
<!-- A Gough-Stewart hexapod: six universal-prismatic legs from the base to the
     platform, each closed by a 3d loop closure (a spherical joint) at the
     platform.  The platform is carried by a virtual arm of three prismatic
     (x, y, z) and three revolute (roll, pitch, yaw) joints, so the arm joints
     j_v are the platform pose: g^-1 is the classical inverse kinematics (leg
     lengths) and g the forward kinematics solved by Newton, the paper's
     eqs. 11-14 case.  SI units, world z up. -->
<robot name="hexapod" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:include filename="upu_leg.xacro"/>

  <xacro:property name="base_radius" value="0.50"/>
  <xacro:property name="platform_radius" value="0.25"/>
  <!-- Attachment pairs: +-half_spread around 0, 120, 240 deg on the base,
       around 60, 180, 300 deg on the platform. -->
  <xacro:property name="half_spread" value="${radians(12)}"/>
  <xacro:property name="z_min" value="0.45"/>
  <xacro:property name="z_max" value="0.75"/>
  <xacro:property name="z_home" value="${(z_min + z_max) / 2}"/>
  <xacro:property name="xy_limit" value="0.10"/>
  <xacro:property name="angle_limit" value="0.20"/>
  <xacro:property name="tool_height" value="0.05"/>

  <link name="base"/>
  <link name="platform_x_link"/>
  <link name="platform_y_link"/>
  <link name="platform_z_link"/>
  <link name="platform_roll_link"/>
  <link name="platform_pitch_link"/>
  <link name="platform"/>
  <link name="tool"/>

  <xacro:macro name="virtual_joint" params="name type parent child axis lower upper">
    <joint name="${name}" type="${type}">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <axis xyz="${axis}"/>
      <limit lower="${lower}" upper="${upper}" effort="0" velocity="1"/>
    </joint>
  </xacro:macro>
  <xacro:virtual_joint name="platform_x" type="prismatic" parent="base" child="platform_x_link" axis="1 0 0" lower="${-xy_limit}" upper="${xy_limit}"/>
  <xacro:virtual_joint name="platform_y" type="prismatic" parent="platform_x_link" child="platform_y_link" axis="0 1 0" lower="${-xy_limit}" upper="${xy_limit}"/>
  <xacro:virtual_joint name="platform_z" type="prismatic" parent="platform_y_link" child="platform_z_link" axis="0 0 1" lower="${z_min}" upper="${z_max}"/>
  <xacro:virtual_joint name="platform_roll" type="revolute" parent="platform_z_link" child="platform_roll_link" axis="1 0 0" lower="${-angle_limit}" upper="${angle_limit}"/>
  <xacro:virtual_joint name="platform_pitch" type="revolute" parent="platform_roll_link" child="platform_pitch_link" axis="0 1 0" lower="${-angle_limit}" upper="${angle_limit}"/>
  <xacro:virtual_joint name="platform_yaw" type="revolute" parent="platform_pitch_link" child="platform" axis="0 0 1" lower="${-angle_limit}" upper="${angle_limit}"/>
  <joint name="tool_mount" type="fixed">
    <parent link="platform"/>
    <child link="tool"/>
    <origin xyz="0 0 ${tool_height}" rpy="0 0 0"/>
  </joint>

  <!-- Leg i from base angle a to platform angle b; the leg frame's z points
       from the base point to the platform point at the home pose. -->
  <xacro:macro name="hexapod_leg" params="index a b">
    <xacro:property name="bx" value="${base_radius * cos(a)}"/>
    <xacro:property name="by" value="${base_radius * sin(a)}"/>
    <xacro:property name="px" value="${platform_radius * cos(b)}"/>
    <xacro:property name="py" value="${platform_radius * sin(b)}"/>
    <xacro:property name="length" value="${sqrt((px - bx)**2 + (py - by)**2 + z_home**2)}"/>
    <xacro:upu_leg name="leg${index}" parent="base"
                   xyz="${bx} ${by} 0" rpy="0 ${acos(z_home / length)} ${atan2(py - by, px - bx)}"
                   distal_link="platform" distal_xyz="${px} ${py} 0"
                   min_length="0.3" max_length="1.2" u_limit="${radians(80)}"/>
  </xacro:macro>
  <xacro:hexapod_leg index="1" a="${-half_spread}" b="${radians(-60) + half_spread}"/>
  <xacro:hexapod_leg index="2" a="${half_spread}" b="${radians(60) - half_spread}"/>
  <xacro:hexapod_leg index="3" a="${radians(120) - half_spread}" b="${radians(60) + half_spread}"/>
  <xacro:hexapod_leg index="4" a="${radians(120) + half_spread}" b="${radians(180) - half_spread}"/>
  <xacro:hexapod_leg index="5" a="${radians(240) - half_spread}" b="${radians(180) + half_spread}"/>
  <xacro:hexapod_leg index="6" a="${radians(240) + half_spread}" b="${radians(300) - half_spread}"/>
</robot>
