<mujoco model="5bar_linkage">
  <!-- MJCF twin of tests/models/5bar_linkage (robot.urdf + robot.yaml, Gepetto example-parallel-robots, BSD-3):
       the same bodies, joint placements and axes; the 6d loop closure as a weld, the motors as actuators. -->
  <compiler angle="radian"/>
  <worldbody>
    <body name="built">
      <body name="rod" pos="0.1 0.14999999999999997 0.04201870900558785" quat="0.5000000000000001 0.5 0.4999999999999999 0.5">
        <joint name="mot1" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
        <body name="rod_2" pos="2.7755575615628914e-17 -0.4599999999999999 0.05000000000000002" quat="1.0 -7.564140435469632e-41 -1.8367099231597973e-40 -3.1076953669832237e-78">
          <joint name="free1" type="hinge" axis="0 0 1"/>
          <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
          <body name="sphere" pos="2.7755575615628914e-17 -0.46 -2.7755575615628914e-17" quat="0.7071067811865476 -1.744113585572468e-30 3.1891698483962565e-30 0.7071067811865475">
            <joint name="closedloop1_A" type="hinge" axis="0 0 1"/>
            <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
          </body>
        </body>
      </body>
      <body name="rod_3" pos="0.10000000000000002 -0.15000000000000008 0.04201870900558799" quat="0.5000000000000001 -0.5 0.4999999999999999 -0.5">
        <joint name="mot2" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
        <body name="end_rod" pos="2.7755575615628914e-17 0.45999999999999996 0.0" quat="-6.123233995736766e-17 -3.5873240686715304e-42 1.8617661982238e-42 1.0">
          <joint name="free2" type="hinge" axis="0 0 1"/>
          <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
          <body name="effector" pos="0.0 -0.5275000000000002 1.3877787807814457e-17" quat="0.5000000000000003 -0.49999999999999983 -0.5000000000000002 -0.49999999999999983">
            <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
          </body>
          <body name="sphere_2" pos="-5.551115123125783e-17 -0.45999999999999985 0.05" quat="1.0 -3.0576304538353712e-30 6.106320379748928e-30 -1.4571677198205088e-16">
            <joint name="closedloop1_B" type="hinge" axis="0 0 1"/>
            <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld name="loop1" body1="sphere" body2="sphere_2" relpose="0 0 0 1 0 0 0"/>
  </equality>
  <actuator>
    <motor name="motor1" joint="mot1"/>
    <motor name="motor2" joint="mot2"/>
  </actuator>
</mujoco>
