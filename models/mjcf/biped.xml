<!--
  mjx_biped robot: a human-scale, torque-controlled biped with 12 hinge actuators.

  Total mass 42.2 kg (pelvis/torso 22 kg, each leg 10.1 kg).
  Leg length 0.86 m from the hip-pitch axis to the sole (thigh 0.40 m, shank 0.40 m,
  ankle axis 0.06 m above the sole); the base origin stands 0.99 m above the ground with
  straight legs and about 0.91 m in the nominal walking crouch.

  Frames: x forward, y left, z up. Per leg (right_*, left_*), from the pelvis down:
  hip_yaw (z), hip_roll (x), hip_pitch (y), knee (y), ankle_pitch (y), ankle_roll (x).
  A positive pitch rotation swings the limb backwards (right-hand rule about +y), so hip
  flexion is negative and knee flexion is positive.

  Collision: only the four 2 cm sole spheres of each foot collide, and only with the terrain
  (contype 1 / conaffinity 0 here, contype 0 / conaffinity 1 on the terrain): MJX reserves a
  contact slot for every candidate pair, so few small geoms keep the step fast. Every other
  robot geom is visual (contype = conaffinity = 0).

  Names are the interface: mjx_biped/robot.py resolves joints, actuators, bodies and the sole
  geoms by these names once; nothing in the package uses a numeric id from this file.
-->
<mujoco model="biped">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="biped">
      <joint type="hinge" damping="1.0" armature="0.05" limited="true"/>
      <geom contype="0" conaffinity="0" group="1" density="0" rgba="0.55 0.6 0.7 1"/>
      <motor ctrllimited="true"/>
      <default class="sole">
        <geom type="sphere" size="0.02" contype="1" conaffinity="0" group="3" condim="3"
              friction="1.0 0.01 0.001" rgba="0.9 0.3 0.2 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.99" childclass="biped">
      <freejoint name="root"/>
      <!-- pelvis and torso as one rigid base (the paper's "CoM" body) -->
      <inertial pos="0 0 0.12" mass="22.0" diaginertia="0.55 0.45 0.25"/>
      <geom name="pelvis" type="box" size="0.09 0.14 0.06" pos="0 0 0"/>
      <geom name="torso" type="box" size="0.10 0.15 0.18" pos="0 0 0.26"/>
      <geom name="head" type="sphere" size="0.09" pos="0 0 0.54"/>
      <!-- a chase camera for renders; trackcom follows the whole robot, not its tilt -->
      <camera name="track" mode="trackcom" pos="0.4 -2.6 0.5" xyaxes="1 0 0 0 0.25 1"/>

      <!-- right leg -->
      <body name="right_hip_yaw_link" pos="0 -0.09 -0.08">
        <joint name="right_hip_yaw" axis="0 0 1" range="-0.5 0.5"/>
        <inertial pos="0 0 -0.02" mass="1.0" diaginertia="0.002 0.002 0.002"/>
        <body name="right_hip_roll_link" pos="0 0 -0.05">
          <joint name="right_hip_roll" axis="1 0 0" range="-0.5 0.5"/>
          <inertial pos="0 0 0" mass="1.0" diaginertia="0.002 0.002 0.002"/>
          <geom name="right_hip" type="sphere" size="0.05"/>
          <body name="right_thigh" pos="0 0 0">
            <joint name="right_hip_pitch" axis="0 1 0" range="-1.8 0.7"/>
            <inertial pos="0 0 -0.17" mass="4.5" diaginertia="0.065 0.065 0.008"/>
            <geom name="right_thigh" type="capsule" fromto="0 0 0 0 0 -0.40" size="0.045"/>
            <body name="right_shank" pos="0 0 -0.40">
              <joint name="right_knee" axis="0 1 0" range="0 2.3"/>
              <inertial pos="0 0 -0.18" mass="2.5" diaginertia="0.035 0.035 0.003"/>
              <geom name="right_shank" type="capsule" fromto="0 0 0 0 0 -0.40" size="0.035"/>
              <body name="right_ankle_link" pos="0 0 -0.40">
                <joint name="right_ankle_pitch" axis="0 1 0" range="-1.0 0.8"/>
                <inertial pos="0 0 0" mass="0.3" diaginertia="0.0003 0.0003 0.0003"/>
                <body name="right_foot" pos="0 0 0">
                  <joint name="right_ankle_roll" axis="1 0 0" range="-0.4 0.4"/>
                  <inertial pos="0.03 0 -0.035" mass="0.8" diaginertia="0.001 0.004 0.004"/>
                  <geom name="right_foot" type="box" size="0.11 0.05 0.02" pos="0.03 0 -0.035"/>
                  <geom name="right_sole_front_left" class="sole" pos="0.13 0.04 -0.04"/>
                  <geom name="right_sole_front_right" class="sole" pos="0.13 -0.04 -0.04"/>
                  <geom name="right_sole_back_left" class="sole" pos="-0.07 0.04 -0.04"/>
                  <geom name="right_sole_back_right" class="sole" pos="-0.07 -0.04 -0.04"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- left leg: the mirror image of the right one -->
      <body name="left_hip_yaw_link" pos="0 0.09 -0.08">
        <joint name="left_hip_yaw" axis="0 0 1" range="-0.5 0.5"/>
        <inertial pos="0 0 -0.02" mass="1.0" diaginertia="0.002 0.002 0.002"/>
        <body name="left_hip_roll_link" pos="0 0 -0.05">
          <joint name="left_hip_roll" axis="1 0 0" range="-0.5 0.5"/>
          <inertial pos="0 0 0" mass="1.0" diaginertia="0.002 0.002 0.002"/>
          <geom name="left_hip" type="sphere" size="0.05"/>
          <body name="left_thigh" pos="0 0 0">
            <joint name="left_hip_pitch" axis="0 1 0" range="-1.8 0.7"/>
            <inertial pos="0 0 -0.17" mass="4.5" diaginertia="0.065 0.065 0.008"/>
            <geom name="left_thigh" type="capsule" fromto="0 0 0 0 0 -0.40" size="0.045"/>
            <body name="left_shank" pos="0 0 -0.40">
              <joint name="left_knee" axis="0 1 0" range="0 2.3"/>
              <inertial pos="0 0 -0.18" mass="2.5" diaginertia="0.035 0.035 0.003"/>
              <geom name="left_shank" type="capsule" fromto="0 0 0 0 0 -0.40" size="0.035"/>
              <body name="left_ankle_link" pos="0 0 -0.40">
                <joint name="left_ankle_pitch" axis="0 1 0" range="-1.0 0.8"/>
                <inertial pos="0 0 0" mass="0.3" diaginertia="0.0003 0.0003 0.0003"/>
                <body name="left_foot" pos="0 0 0">
                  <joint name="left_ankle_roll" axis="1 0 0" range="-0.4 0.4"/>
                  <inertial pos="0.03 0 -0.035" mass="0.8" diaginertia="0.001 0.004 0.004"/>
                  <geom name="left_foot" type="box" size="0.11 0.05 0.02" pos="0.03 0 -0.035"/>
                  <geom name="left_sole_front_left" class="sole" pos="0.13 0.04 -0.04"/>
                  <geom name="left_sole_front_right" class="sole" pos="0.13 -0.04 -0.04"/>
                  <geom name="left_sole_back_left" class="sole" pos="-0.07 0.04 -0.04"/>
                  <geom name="left_sole_back_right" class="sole" pos="-0.07 -0.04 -0.04"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Torque limits (N m) as control ranges: the env scales a policy output in [-1, 1] by these. -->
  <actuator>
    <motor name="right_hip_yaw" joint="right_hip_yaw" ctrlrange="-60 60"/>
    <motor name="right_hip_roll" joint="right_hip_roll" ctrlrange="-120 120"/>
    <motor name="right_hip_pitch" joint="right_hip_pitch" ctrlrange="-150 150"/>
    <motor name="right_knee" joint="right_knee" ctrlrange="-200 200"/>
    <motor name="right_ankle_pitch" joint="right_ankle_pitch" ctrlrange="-80 80"/>
    <motor name="right_ankle_roll" joint="right_ankle_roll" ctrlrange="-40 40"/>
    <motor name="left_hip_yaw" joint="left_hip_yaw" ctrlrange="-60 60"/>
    <motor name="left_hip_roll" joint="left_hip_roll" ctrlrange="-120 120"/>
    <motor name="left_hip_pitch" joint="left_hip_pitch" ctrlrange="-150 150"/>
    <motor name="left_knee" joint="left_knee" ctrlrange="-200 200"/>
    <motor name="left_ankle_pitch" joint="left_ankle_pitch" ctrlrange="-80 80"/>
    <motor name="left_ankle_roll" joint="left_ankle_roll" ctrlrange="-40 40"/>
  </actuator>
</mujoco>
