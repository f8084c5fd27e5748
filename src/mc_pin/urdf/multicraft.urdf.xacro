<?xml version="1.0"?>
<!-- MultiCraft (Lillekjendlie et al. 1995): a passive serial arm (universal joint,
     long prismatic joint, universal joint, optional wrist rotation) moved by five
     linear actuators built in parallel around it.  Nominal geometry: the
     numbers below, SI units.  World z up, base universal-joint centre at the origin.

     Arm: Craig modified-DH links.  At j_v = (0, 0, l, 0, 0) the tube is vertical
     and the tool points up with its axes along the world axes.  Frame 0 has z
     along joint 1 (world x): world -> frame 0 is the fixed rotation Ry(pi/2).

     Positions on the tube and on the tool base are given below in "home axes",
     the world axes at j_v = 0, and converted to link frames:
       tube (MDH frame 3):      x3 = -y, y3 = x, z3 = z   -> (-vy, vx, vz)
       tool_base (MDH frame 5): x5 = -x, y5 = z, z5 = y   -> (-vx, vz, vy)
     Azimuths are measured in the home x-y plane from x. -->
<robot name="multicraft" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="wrist_rotation" default="false"/>
  <xacro:property name="wrist_rotation" value="$(arg wrist_rotation)"/>
  <xacro:include filename="mdh_link.xacro"/>
  <xacro:include filename="upu_leg.xacro"/>

  <!-- Arm workspace: the paper's +-45 deg and 0.8-1.4 m, with a margin. -->
  <xacro:property name="theta_limit" value="${radians(50)}"/>
  <xacro:property name="l_min" value="0.75"/>
  <xacro:property name="l_max" value="1.45"/>
  <xacro:property name="l_home" value="1.1"/>
  <xacro:property name="tool_length" value="0.10"/>

  <!-- Modified-DH table (alpha_{i-1}, a_{i-1}, theta_i, d_i); the joint
       variable adds to theta_i (revolute) or d_i (prismatic). -->
  <xacro:property name="alpha0" value="0.0"/>
  <xacro:property name="a0" value="0.0"/>
  <xacro:property name="theta1" value="0.0"/>
  <xacro:property name="d1" value="0.0"/>
  <xacro:property name="alpha1" value="${-pi / 2}"/>
  <xacro:property name="a1" value="0.0"/>
  <xacro:property name="theta2" value="${pi / 2}"/>
  <xacro:property name="d2" value="0.0"/>
  <xacro:property name="alpha2" value="${-pi / 2}"/>
  <xacro:property name="a2" value="0.0"/>
  <xacro:property name="theta3" value="${pi / 2}"/>
  <xacro:property name="d3" value="0.0"/>
  <xacro:property name="alpha3" value="${-pi / 2}"/>
  <xacro:property name="a3" value="0.0"/>
  <xacro:property name="theta4" value="${pi / 2}"/>
  <xacro:property name="d4" value="0.0"/>
  <xacro:property name="alpha4" value="${-pi / 2}"/>
  <xacro:property name="a4" value="0.0"/>
  <xacro:property name="theta5" value="${pi / 2}"/>
  <xacro:property name="d5" value="0.0"/>
  <!-- Link 6 (wrist rotation, or the fixed tool transform when n = 5). -->
  <xacro:property name="alpha5" value="${-pi / 2}"/>
  <xacro:property name="a5" value="0.0"/>
  <xacro:property name="theta6" value="${pi}"/>
  <xacro:property name="d6" value="0.0"/>

  <!-- Legs. -->
  <xacro:property name="base_radius" value="0.50"/>
  <xacro:property name="tube_radius" value="0.12"/>
  <xacro:property name="tube_drop" value="0.10"/>
  <xacro:property name="wrist_radius" value="0.20"/>
  <xacro:property name="wrist_drop" value="0.40"/>
  <xacro:property name="tool_base_radius" value="0.15"/>
  <xacro:property name="base_leg_min" value="0.25"/>
  <xacro:property name="base_leg_max" value="1.85"/>
  <xacro:property name="wrist_leg_min" value="0.25"/>
  <xacro:property name="wrist_leg_max" value="0.60"/>
  <xacro:property name="u_limit" value="${radians(80)}"/>

  <link name="base"/>
  <link name="arm_frame0"/>
  <link name="arm_link1"/>
  <link name="arm_link2"/>
  <link name="tube"/>
  <link name="arm_link4"/>
  <link name="tool_base"/>
  <link name="tool"/>

  <joint name="arm_frame0_mount" type="fixed">
    <parent link="base"/>
    <child link="arm_frame0"/>
    <origin xyz="0 0 0" rpy="0 ${pi / 2} 0"/>
  </joint>
  <xacro:mdh_link name="arm_theta1" parent="arm_frame0" child="arm_link1" type="revolute"
                  alpha="${alpha0}" a="${a0}" theta="${theta1}" d="${d1}" lower="${-theta_limit}" upper="${theta_limit}"/>
  <xacro:mdh_link name="arm_theta2" parent="arm_link1" child="arm_link2" type="revolute"
                  alpha="${alpha1}" a="${a1}" theta="${theta2}" d="${d2}" lower="${-theta_limit}" upper="${theta_limit}"/>
  <xacro:mdh_link name="arm_l" parent="arm_link2" child="tube" type="prismatic"
                  alpha="${alpha2}" a="${a2}" theta="${theta3}" d="${d3}" lower="${l_min}" upper="${l_max}"/>
  <xacro:mdh_link name="arm_theta4" parent="tube" child="arm_link4" type="revolute"
                  alpha="${alpha3}" a="${a3}" theta="${theta4}" d="${d4}" lower="${-theta_limit}" upper="${theta_limit}"/>
  <xacro:mdh_link name="arm_theta5" parent="arm_link4" child="tool_base" type="revolute"
                  alpha="${alpha4}" a="${a4}" theta="${theta5}" d="${d5}" lower="${-theta_limit}" upper="${theta_limit}"/>

  <xacro:if value="${wrist_rotation}">
    <link name="flange"/>
    <xacro:mdh_link name="arm_theta6" parent="tool_base" child="flange" type="revolute"
                    alpha="${alpha5}" a="${a5}" theta="${theta6}" d="${d6}" lower="${-pi}" upper="${pi}"/>
    <joint name="tool_mount" type="fixed">
      <parent link="flange"/>
      <child link="tool"/>
      <origin xyz="0 0 ${tool_length}" rpy="0 0 0"/>
    </joint>
    <transmission name="arm_theta6_drive">
      <type>transmission_interface/SimpleTransmission</type>
      <joint name="arm_theta6">
        <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
      </joint>
      <actuator name="wrist_motor">
        <mechanicalReduction>1</mechanicalReduction>
      </actuator>
    </transmission>
  </xacro:if>
  <xacro:unless value="${wrist_rotation}">
    <!-- Rx(alpha5) Rz(theta6) Tz(tool_length): the tool points along world z at home. -->
    <joint name="tool_mount" type="fixed">
      <parent link="tool_base"/>
      <child link="tool"/>
      <origin xyz="0 ${-tool_length * sin(alpha5)} ${tool_length * cos(alpha5)}" rpy="${pi / 2} 0 ${pi}"/>
    </joint>
  </xacro:unless>

  <!-- Base legs 1-3: proximal centres on the base plane, distal centres on the tube. -->
  <xacro:macro name="base_leg" params="index azimuth">
    <xacro:property name="c" value="${cos(radians(azimuth))}"/>
    <xacro:property name="s" value="${sin(radians(azimuth))}"/>
    <!-- Tilt of the leg from vertical, towards the tube, at l = l_home. -->
    <xacro:property name="beta" value="${atan2(tube_radius - base_radius, l_home - tube_drop)}"/>
    <xacro:upu_leg name="leg${index}" parent="base"
                   xyz="${base_radius * c} ${base_radius * s} 0" rpy="0 ${beta} ${radians(azimuth)}"
                   distal_link="tube" distal_xyz="${-tube_radius * s} ${tube_radius * c} ${-tube_drop}"
                   min_length="${base_leg_min}" max_length="${base_leg_max}" u_limit="${u_limit}"/>
  </xacro:macro>
  <xacro:base_leg index="1" azimuth="90"/>
  <xacro:base_leg index="2" azimuth="210"/>
  <xacro:base_leg index="3" azimuth="330"/>

  <!-- Wrist legs 4-5: proximal centres on the tube, distal centres on the tool base. -->
  <xacro:macro name="wrist_leg" params="index azimuth">
    <xacro:property name="c" value="${cos(radians(azimuth))}"/>
    <xacro:property name="s" value="${sin(radians(azimuth))}"/>
    <xacro:property name="beta" value="${atan2(tool_base_radius - wrist_radius, wrist_drop)}"/>
    <!-- Tube frame = Rz(-pi/2) in home axes, so the leg frame Rz(azimuth) Ry(beta) becomes Rz(azimuth + pi/2) Ry(beta). -->
    <xacro:upu_leg name="leg${index}" parent="tube"
                   xyz="${-wrist_radius * s} ${wrist_radius * c} ${-wrist_drop}" rpy="0 ${beta} ${radians(azimuth) + pi / 2}"
                   distal_link="tool_base" distal_xyz="${-tool_base_radius * c} 0 ${tool_base_radius * s}"
                   min_length="${wrist_leg_min}" max_length="${wrist_leg_max}" u_limit="${u_limit}"/>
  </xacro:macro>
  <xacro:wrist_leg index="4" azimuth="90"/>
  <xacro:wrist_leg index="5" azimuth="0"/>
</robot>
