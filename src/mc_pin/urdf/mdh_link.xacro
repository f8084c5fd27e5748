<?xml version="1.0"?>
<!-- One Craig modified-DH link: the joint origin is Rx(alpha) Tx(a) Rz(theta) Tz(d)
     and the joint moves about (revolute) or along (prismatic) its z axis, so the
     joint variable adds to theta or to d.  The rpy below is the exact URDF
     (Rz(yaw) Ry(pitch) Rx(roll)) decomposition of Rx(alpha) Rz(theta), with the
     gimbal-lock case (|sin(alpha) sin(theta)| = 1) handled by setting roll = 0. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="mdh_link" params="name parent child type alpha a theta d lower upper">
    <xacro:property name="r31" value="${sin(alpha) * sin(theta)}"/>
    <xacro:property name="locked" value="${fabs(fabs(r31) - 1.0) &lt; 1e-12}"/>
    <xacro:property name="pitch" value="${-asin(max(-1.0, min(1.0, r31)))}"/>
    <xacro:property name="roll" value="${0.0 if locked else atan2(sin(alpha) * cos(theta), cos(alpha))}"/>
    <xacro:property name="yaw" value="${atan2(sin(theta), cos(alpha) * cos(theta)) if locked else atan2(cos(alpha) * sin(theta), cos(theta))}"/>
    <joint name="${name}" type="${type}">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${a} ${-d * sin(alpha)} ${d * cos(alpha)}" rpy="${roll} ${pitch} ${yaw}"/>
      <axis xyz="0 0 1"/>
      <limit lower="${lower}" upper="${upper}" effort="0" velocity="1"/>
    </joint>
  </xacro:macro>
</robot>
