<?xml version="1.0"?>
<!-- A five-joint serial arm whose fourth joint is a <mimic> of the third on the path to the tool
     (value = -2 * elbow + 0.1 rad), and a two-finger gripper whose second finger mimics the first
     (off the path: ignored).  Written for mc-pin's tests; modified-DH origins, axes along +z. -->
<robot name="mimic_arm">
  <link name="base"/><link name="shoulder"/><link name="upper_arm"/><link name="forearm"/>
  <link name="wrist"/><link name="palm"/><link name="tool"/><link name="finger_a"/><link name="finger_b"/>
  <joint name="base_yaw" type="revolute">
    <parent link="base"/><child link="shoulder"/><origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="1"/>
  </joint>
  <joint name="shoulder_pitch" type="revolute">
    <parent link="shoulder"/><child link="upper_arm"/><origin xyz="0.05 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="10" velocity="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/><origin xyz="0.4 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.0" upper="1.0" effort="10" velocity="1"/>
  </joint>
  <!-- Follows the elbow through a belt: its own limit is never reached on its own. -->
  <joint name="wrist_follow" type="revolute">
    <parent link="forearm"/><child link="wrist"/><origin xyz="0.35 0 0.06"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/>
    <mimic joint="elbow" multiplier="-2" offset="0.1"/>
  </joint>
  <joint name="wrist_roll" type="revolute">
    <parent link="wrist"/><child link="palm"/><origin xyz="0.1 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="palm"/><child link="tool"/><origin xyz="0.02 0.03 0.12" rpy="0.1 0.2 0.3"/>
  </joint>
  <joint name="finger_a_joint" type="prismatic">
    <parent link="palm"/><child link="finger_a"/><origin xyz="0 0.02 0.08"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="10" velocity="1"/>
  </joint>
  <joint name="finger_b_joint" type="prismatic">
    <parent link="palm"/><child link="finger_b"/><origin xyz="0 -0.02 0.08"/><axis xyz="0 -1 0"/>
    <limit lower="0.01" upper="0.04" effort="10" velocity="1"/>
    <mimic joint="finger_a_joint"/>
  </joint>
  <transmission name="gripper_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="finger_b_joint"><hardwareInterface>PositionJointInterface</hardwareInterface></joint>
    <actuator name="gripper_motor"/>
  </transmission>
</robot>
