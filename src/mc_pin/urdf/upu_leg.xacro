<?xml version="1.0"?>
<!-- One linear actuator leg: a proximal universal joint (u1 about the leg frame's
     y axis, which the caller points tangentially; u2 about the rotated x axis),
     then the actuated prismatic joint along the leg z axis.  The leg frame
     origin is the proximal joint centre and the prismatic joint has no offset,
     so the joint value is the distance between the two joint centres.  The
     distal universal joint is the 3d loop closure at the rod's end. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="upu_leg" params="name parent xyz rpy distal_link distal_xyz min_length max_length u_limit">
    <link name="${name}_cardan"/>
    <link name="${name}_cylinder"/>
    <link name="${name}_rod"/>
    <joint name="${name}_u1" type="revolute">
      <parent link="${parent}"/>
      <child link="${name}_cardan"/>
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <axis xyz="0 1 0"/>
      <limit lower="${-u_limit}" upper="${u_limit}" effort="0" velocity="1"/>
    </joint>
    <joint name="${name}_u2" type="revolute">
      <parent link="${name}_cardan"/>
      <child link="${name}_cylinder"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <axis xyz="1 0 0"/>
      <limit lower="${-u_limit}" upper="${u_limit}" effort="0" velocity="1"/>
    </joint>
    <joint name="${name}_length" type="prismatic">
      <parent link="${name}_cylinder"/>
      <child link="${name}_rod"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <axis xyz="0 0 1"/>
      <limit lower="${min_length}" upper="${max_length}" effort="0" velocity="1"/>
    </joint>
    <transmission name="${name}_drive">
      <type>transmission_interface/SimpleTransmission</type>
      <joint name="${name}_length">
        <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
      </joint>
      <actuator name="${name}_motor">
        <mechanicalReduction>1</mechanicalReduction>
      </actuator>
    </transmission>
    <loop_closure name="${name}" type="3d">
      <frame1 link="${name}_rod" xyz="0 0 0" rpy="0 0 0"/>
      <frame2 link="${distal_link}" xyz="${distal_xyz}" rpy="0 0 0"/>
    </loop_closure>
  </xacro:macro>
</robot>
