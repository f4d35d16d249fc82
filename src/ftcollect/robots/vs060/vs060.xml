<!--
  Denso VS060, 6-axis arm. Every number is derived in README.md beside this file.
  Frames: base at the mounting face, all joint rpy = 0, at q = 0 the arm points straight up
  and the flange site sits at (-0.010, 0, 1.020).
  Servo: one integrator-type actuator per joint. The controller writes act = q_des(t0) +
  (kv/kp) qd_des and ctrl = qd_des at the start of each control period, so the target ramps
  linearly through the period (the servo's interpolation) with velocity feed-forward.
  The controller's model-based feed-forward (gravity + Coriolis of arm and tool, from the
  state at the start of each period) is added by SimRobot as qfrc_applied.
  Euler integration: the servo's kv*dt/I <= 0.7 and kp*dt^2/I <= 0.03 on every joint, well
  inside its stability region, and it is ~20 % cheaper per step than implicitfast.
-->
<mujoco model="vs060">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" cone="elliptic"/>

  <default>
    <default class="vs060">
      <joint damping="0" frictionloss="0"/>
      <general dyntype="integrator" gaintype="fixed" biastype="affine" forcelimited="true"/>
      <!-- visual: the arm's shape, no collisions; collision: capsules (analytic contacts) -->
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.93 0.93 0.93 1"/>
      </default>
      <default class="collision">
        <geom type="capsule" contype="1" conaffinity="3" group="3" density="0" rgba="0.9 0.5 0.2 0.4"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="vs060">
      <geom class="visual" name="base_plate_visual" type="box" size="0.08 0.08 0.01" pos="0 0 0.01"/>
      <geom class="visual" name="base_column_visual" type="cylinder" size="0.07 0.08" pos="0 0 0.1"/>
      <geom class="collision" name="base_collision" fromto="0 0 0.075 0 0 0.11" size="0.075"/>

      <body name="link1" pos="0 0 0.1815">
        <inertial pos="0.013885 -0.005997 0.043991" mass="4.327" diaginertia="0.025492 0.032502 0.017790"/>
        <joint name="joint1" axis="0 0 1" range="-2.96706 2.96706" armature="0.20"/>
        <geom class="visual" name="link1_body_visual" type="cylinder" size="0.068 0.06" pos="0 0 0.06"/>
        <geom class="visual" name="link1_shoulder_visual" type="cylinder" fromto="0 -0.07 0.1635 0 0.07 0.1635" size="0.062"/>
        <geom class="collision" name="link1_collision" fromto="0 0 0.07 0 0 0.09" size="0.07"/>
        <geom class="collision" name="link1_shoulder_collision" fromto="0 -0.06 0.1635 0 0.06 0.1635" size="0.065"/>

        <body name="link2" pos="0 0 0.1635">
          <inertial pos="0.015837 0.010087 0.073696" mass="9.475" diaginertia="0.108024 0.112871 0.025579"/>
          <joint name="joint2" axis="0 1 0" range="-2.094395 2.094395" armature="0.20"/>
          <geom class="visual" name="link2_arm_visual" type="box" size="0.045 0.05 0.11" pos="0 0 0.15"/>
          <geom class="collision" name="link2_collision" fromto="0 0 0.08 0 0 0.22" size="0.055"/>

          <body name="link3" pos="0 0 0.305">
            <inertial pos="0.011544 0.006203 0.057408" mass="4.097" diaginertia="0.015999 0.016882 0.006380"/>
            <joint name="joint3" axis="0 1 0" range="-2.181662 2.70526" armature="0.10"/>
            <geom class="visual" name="link3_elbow_visual" type="cylinder" fromto="0 -0.055 0 0 0.055 0" size="0.055"/>
            <geom class="visual" name="link3_forearm_visual" type="cylinder" size="0.045 0.05" pos="-0.010 0 0.1"/>
            <geom class="collision" name="link3_elbow_collision" fromto="0 -0.05 0 0 0.05 0" size="0.055"/>
            <geom class="collision" name="link3_forearm_collision" fromto="-0.010 0 0.085 -0.010 0 0.125" size="0.045"/>

            <body name="link4" pos="-0.010 0 0.1645">
              <inertial pos="0.003998 -0.004975 0.052919" mass="1.779" diaginertia="0.005106 0.005266 0.002621"/>
              <joint name="joint4" axis="0 0 1" range="-4.712389 4.712389" armature="0.03"/>
              <geom class="visual" name="link4_forearm_visual" type="cylinder" size="0.04 0.045" pos="0 0 0.045"/>
              <geom class="visual" name="link4_fork_visual" type="box" size="0.03 0.042 0.02" pos="0 0 0.11"/>
              <geom class="collision" name="link4_collision" fromto="0 0 0.04 0 0 0.07" size="0.04"/>

              <body name="link5" pos="0 0 0.1355">
                <inertial pos="0.011902 0.010398 0.004739" mass="1.211" diaginertia="0.001093 0.001615 0.001629"/>
                <joint name="joint5" axis="0 1 0" range="-2.094395 2.094395" armature="0.03"/>
                <geom class="visual" name="link5_wrist_visual" type="cylinder" fromto="0 -0.035 0 0 0.035 0" size="0.035"/>
                <geom class="visual" name="link5_neck_visual" type="cylinder" size="0.03 0.015" pos="0 0 0.04"/>
                <geom class="collision" name="link5_collision" fromto="0 -0.03 0 0 0.03 0" size="0.038"/>

                <body name="link6" pos="0 0 0.070">
                  <inertial pos="0 0 -0.005" mass="0.15" diaginertia="1.625e-05 1.625e-05 3.0e-05"/>
                  <joint name="joint6" axis="0 0 1" range="-6.283185 6.283185" armature="0.02"/>
                  <geom class="visual" name="link6_flange_visual" type="cylinder" size="0.02 0.005" pos="0 0 -0.005"/>
                  <site name="flange"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="base" body2="link1"/>
  </contact>

  <!-- kp = I w^2, kv = 2 I w with w = 2 pi 20 Hz, I = armature + typical link inertia (README) -->
  <actuator>
    <general class="vs060" name="servo1" joint="joint1" gainprm="11000" biasprm="0 -11000 -176" forcerange="-100 100"/>
    <general class="vs060" name="servo2" joint="joint2" gainprm="19000" biasprm="0 -19000 -300" forcerange="-150 150"/>
    <general class="vs060" name="servo3" joint="joint3" gainprm="6300" biasprm="0 -6300 -100" forcerange="-80 80"/>
    <general class="vs060" name="servo4" joint="joint4" gainprm="630" biasprm="0 -630 -10" forcerange="-25 25"/>
    <general class="vs060" name="servo5" joint="joint5" gainprm="630" biasprm="0 -630 -10" forcerange="-25 25"/>
    <general class="vs060" name="servo6" joint="joint6" gainprm="350" biasprm="0 -350 -5.5" forcerange="-15 15"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 1.5707963 0 1.5707963 0" act="0 0 1.5707963 0 1.5707963 0"/>
  </keyframe>
</mujoco>
