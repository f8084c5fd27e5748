<?xml version="1.0"?>
<!-- A Tricept-like arm: a passive central leg (universal joint at the base,
     prismatic tube) carrying a serial two-axis wrist whose motors are actuated
     directly, positioned by three universal-prismatic legs from the base to
     the tube's end (3d loop closures).  Arm joints j_v: the central leg's two
     angles and length, then the two wrist angles; actuators: the three leg
     lengths and the two wrist motors.  SI units, world z up. -->
<robot name="tricept" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:include filename="upu_leg.xacro"/>

  <xacro:property name="base_radius" value="0.45"/>
  <xacro:property name="head_radius" value="0.15"/>
  <xacro:property name="l_min" value="0.7"/>
  <xacro:property name="l_max" value="1.2"/>
  <xacro:property name="l_home" value="${(l_min + l_max) / 2}"/>
  <xacro:property name="tilt_limit" value="${radians(30)}"/>
  <xacro:property name="wrist_limit" value="${radians(90)}"/>
  <xacro:property name="wrist_offset" value="0.10"/>
  <xacro:property name="tool_length" value="0.12"/>

  <link name="base"/>
  <link name="central_cardan"/>
  <link name="central_cylinder"/>
  <link name="tube"/>
  <link name="wrist"/>
  <link name="flange"/>
  <link name="tool"/>

  <xacro:macro name="revolute" params="name parent child xyz axis lower upper">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${xyz}" rpy="0 0 0"/>
      <axis xyz="${axis}"/>
      <limit lower="${lower}" upper="${upper}" effort="0" velocity="1"/>
    </joint>
  </xacro:macro>
  <xacro:revolute name="central_u1" parent="base" child="central_cardan" xyz="0 0 0" axis="1 0 0" lower="${-tilt_limit}" upper="${tilt_limit}"/>
  <xacro:revolute name="central_u2" parent="central_cardan" child="central_cylinder" xyz="0 0 0" axis="0 1 0" lower="${-tilt_limit}" upper="${tilt_limit}"/>
  <joint name="central_length" type="prismatic">
    <parent link="central_cylinder"/>
    <child link="tube"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="${l_min}" upper="${l_max}" effort="0" velocity="1"/>
  </joint>
  <xacro:revolute name="wrist_a" parent="tube" child="wrist" xyz="0 0 ${wrist_offset}" axis="0 0 1" lower="${-wrist_limit}" upper="${wrist_limit}"/>
  <xacro:revolute name="wrist_b" parent="wrist" child="flange" xyz="0 0 0.05" axis="0 1 0" lower="${-wrist_limit}" upper="${wrist_limit}"/>
  <joint name="tool_mount" type="fixed">
    <parent link="flange"/>
    <child link="tool"/>
    <origin xyz="0 0 ${tool_length}" rpy="0 0 0"/>
  </joint>
  <xacro:macro name="motor" params="joint">
    <transmission name="${joint}_drive">
      <type>transmission_interface/SimpleTransmission</type>
      <joint name="${joint}"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
      <actuator name="${joint}_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
    </transmission>
  </xacro:macro>
  <xacro:motor joint="wrist_a"/>
  <xacro:motor joint="wrist_b"/>

  <xacro:macro name="tricept_leg" params="index azimuth">
    <xacro:property name="c" value="${cos(radians(azimuth))}"/>
    <xacro:property name="s" value="${sin(radians(azimuth))}"/>
    <xacro:upu_leg name="leg${index}" parent="base"
                   xyz="${base_radius * c} ${base_radius * s} 0" rpy="0 ${atan2(head_radius - base_radius, l_home)} ${radians(azimuth)}"
                   distal_link="tube" distal_xyz="${head_radius * c} ${head_radius * s} 0"
                   min_length="0.5" max_length="1.5" u_limit="${radians(80)}"/>
  </xacro:macro>
  <xacro:tricept_leg index="1" azimuth="90"/>
  <xacro:tricept_leg index="2" azimuth="210"/>
  <xacro:tricept_leg index="3" azimuth="330"/>
</robot>
