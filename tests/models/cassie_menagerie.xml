<mujoco model="cassie">
  <!-- Kinematics of google-deepmind/mujoco_menagerie agility_cassie/cassie.xml (Apache-2.0): bodies, joints, equality
       constraints and actuators as written; meshes, geoms, inertias, damping and the scene left out. -->
  <compiler eulerseq="zyx" autolimits="true"/>
  <worldbody>
    <body name="cassie-pelvis" pos="0 0 1.1">
      <freejoint/>
      <body name="left-hip-roll" pos="0.021 0.135 0" xyaxes="0 0 -1 0 1 0">
        <joint name="left-hip-roll" type="hinge" range="-15 22.5"/>
        <body name="left-hip-yaw" pos="0 0 -0.07" xyaxes="0 0 1 0 1 0">
          <joint name="left-hip-yaw" type="hinge" range="-22.5 22.5"/>
          <body name="left-hip-pitch" pos="0 0 -0.09" xyaxes="0 0 -1 1 0 0">
            <joint name="left-hip-pitch" type="hinge" range="-50 80"/>
            <body name="left-achilles-rod" pos="0 0 0.045" xyaxes="0.7922 -0.60599 -0.072096 0.60349 0.79547 -0.054922">
              <joint name="left-achilles-rod" type="ball"/>
            </body>
            <body name="left-knee" pos="0.12 0 0.0045" xyaxes="0.70711 -0.70711 0 0.70711 0.70711 0">
              <joint name="left-knee" type="hinge" ref="-45" range="-164 -37"/>
              <body name="left-knee-spring" pos="0.06068 0.08241 0"/>
              <body name="left-shin" pos="0.06068 0.04741 0">
                <joint name="left-shin" type="hinge" range="-20 20" stiffness="1500"/>
                <body name="left-tarsus" pos="0.43476 0.02 0" xyaxes="0.52992 0.84805 0 -0.84805 0.52992 0">
                  <joint name="left-tarsus" type="hinge" ref="58" range="50 170"/>
                  <body name="left-heel-spring" pos="-0.01269 -0.03059 0.00092" xyaxes="-0.91211 0.40829 0.036948 -0.40992 -0.90952 -0.068841">
                    <joint name="left-heel-spring" type="hinge" stiffness="1250"/>
                  </body>
                  <body name="left-foot-crank" pos="0.058 -0.034 0.02275">
                    <joint name="left-foot-crank" type="hinge" range="-140 -30"/>
                    <body name="left-plantar-rod" pos="0.055 0 -0.00791">
                      <joint name="left-plantar-rod" type="hinge"/>
                    </body>
                  </body>
                  <body name="left-foot" pos="0.408 -0.04 0">
                    <joint name="left-foot" type="hinge" range="-140 -30"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right-hip-roll" pos="0.021 -0.135 0" xyaxes="0 0 -1 0 1 0">
        <joint name="right-hip-roll" type="hinge" range="-22.5 15"/>
        <body name="right-hip-yaw" pos="0 0 -0.07" xyaxes="0 0 1 0 1 0">
          <joint name="right-hip-yaw" type="hinge" range="-22.5 22.5"/>
          <body name="right-hip-pitch" pos="0 0 -0.09" xyaxes="0 0 -1 1 0 0">
            <joint name="right-hip-pitch" type="hinge" range="-50 80"/>
            <body name="right-achilles-rod" pos="0 0 -0.045" xyaxes="0.7922 -0.60599 0.072096 0.60349 0.79547 0.054922">
              <joint name="right-achilles-rod" type="ball"/>
            </body>
            <body name="right-knee" pos="0.12 0 -0.0045" xyaxes="0.70711 -0.70711 0 0.70711 0.70711 0">
              <joint name="right-knee" type="hinge" ref="-45" range="-164 -37"/>
              <body name="right-knee-spring" pos="0.06068 0.08241 0"/>
              <body name="right-shin" pos="0.06068 0.04741 0">
                <joint name="right-shin" type="hinge" range="-20 20" stiffness="1500"/>
                <body name="right-tarsus" pos="0.43476 0.02 0" xyaxes="0.52992 0.84805 0 -0.84805 0.52992 0">
                  <joint name="right-tarsus" type="hinge" ref="58" range="50 170"/>
                  <body name="right-heel-spring" pos="-0.01269 -0.03059 -0.00092" xyaxes="-0.91211 0.40829 -0.036948 -0.40992 -0.90952 0.068841">
                    <joint name="right-heel-spring" type="hinge" stiffness="1250"/>
                  </body>
                  <body name="right-foot-crank" pos="0.058 -0.034 -0.02275">
                    <joint name="right-foot-crank" type="hinge" range="-140 -30"/>
                    <body name="right-plantar-rod" pos="0.055 0 0.00791">
                      <joint name="right-plantar-rod" type="hinge"/>
                    </body>
                  </body>
                  <body name="right-foot" pos="0.408 -0.04 0">
                    <joint name="right-foot" type="hinge" range="-140 -30"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <connect body1="left-plantar-rod"   body2="left-foot"         anchor="0.35012 0 0"/>
    <connect body1="left-achilles-rod"  body2="left-heel-spring"  anchor="0.5012 0 0"/>
    <connect body1="right-plantar-rod"  body2="right-foot"        anchor="0.35012 0 0"/>
    <connect body1="right-achilles-rod" body2="right-heel-spring" anchor="0.5012 0 0"/>
  </equality>
  <actuator>
    <motor name="left-hip-roll" joint="left-hip-roll" gear="25"/>
    <motor name="left-hip-yaw" joint="left-hip-yaw" gear="25"/>
    <motor name="left-hip-pitch" joint="left-hip-pitch" gear="25"/>
    <motor name="left-knee" joint="left-knee" gear="25"/>
    <motor name="left-foot" joint="left-foot" gear="25"/>
    <motor name="right-hip-roll" joint="right-hip-roll" gear="25"/>
    <motor name="right-hip-yaw" joint="right-hip-yaw" gear="25"/>
    <motor name="right-hip-pitch" joint="right-hip-pitch" gear="25"/>
    <motor name="right-knee" joint="right-knee" gear="25"/>
    <motor name="right-foot" joint="right-foot" gear="25"/>
  </actuator>
</mujoco>
