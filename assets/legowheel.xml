<!--
  LegoWheel: skid-steer wheeled-legged vehicle (Xu et al., CJME 2025), the single source of
  truth for geometry, masses and limits. Every other model (the tire model, the MPC's model,
  the HAA variant) is built from this file or checked against it.

  Frames: x forward, y left, z up. Legs LF, RF, LH, RH, each hip pitch (HFE), knee pitch (KFE)
  and a driven wheel; no hip abduction (HAA). Joint angle 0 points the link straight down;
  a positive pitch swings the link backwards (right-hand rule about +y).

  Chosen numbers (the paper gives leg length, wheel diameter, motor limit and friction only):
    trunk 0.44 x 0.24 x 0.10 m box, 7.6 kg (inertia of the box); hips at x = +-0.22 m
    (wheelbase 0.44 m), y = +-0.16 m
    thigh 0.15 m, 0.50 kg, shank 0.15 m, 0.30 kg (inertias of their capsules); wheel radius 0.075 m, width 0.04 m, 1.10 kg (hub motor:
    a solid disk, axle inertia 0.5 m r^2 = 0.00309 kg m^2)
    wheel centres at y = +-0.21 m (track width B = 0.42 m); total mass 15.2 kg
    12 torque motors, |tau| <= 33.5 N m; rotor inertia (armature) 0.005 kg m^2 on leg joints
    and 0.001 kg m^2 on wheels.

  Wheel contact: a sphere of the wheel radius with condim=1, i.e. MuJoCo supplies only the
  normal force; the tangential (tire) forces come from legowheel_gym.tire (Eq. 7 and 37).
-->
<mujoco model="legowheel">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <visual>
    <quality shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
  </visual>

  <default>
    <default class="legowheel">
      <joint damping="0.0" armature="0.005"/>
      <motor ctrlrange="-33.5 33.5" forcerange="-33.5 33.5"/>
      <geom contype="2" conaffinity="1" condim="3" friction="0.5 0.005 0.0001" rgba="0.3 0.3 0.35 1"/>
      <default class="hfe">
        <joint axis="0 1 0" range="-1.6 1.6"/>
      </default>
      <default class="kfe">
        <joint axis="0 1 0" range="-2.7 0.0"/>
      </default>
      <default class="wheel">
        <joint axis="0 1 0" armature="0.001" damping="0.0"/>
      </default>
      <default class="thigh">
        <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.15" mass="0" rgba="0.85 0.45 0.1 1"/>
      </default>
      <default class="shank">
        <geom type="capsule" size="0.014" fromto="0 0 0 0 0 -0.15" mass="0" rgba="0.85 0.45 0.1 1"/>
      </default>
      <default class="wheel_visual">
        <geom type="cylinder" size="0.075 0.02" euler="1.5707963 0 0" mass="0" contype="0" conaffinity="0" group="1" rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="wheel_collision">
        <geom type="sphere" size="0.075" mass="0" condim="1" priority="1" group="3" rgba="0.1 0.1 0.1 0.0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="trunk" rgba="0.2 0.35 0.6 1"/>
    <material name="hub" rgba="0.7 0.7 0.7 1"/>
  </asset>

  <worldbody>
    <body name="trunk" pos="0 0 0.3226" childclass="legowheel">
      <freejoint name="root"/>
      <!-- explicit inertials everywhere: MuJoCo and Pinocchio's MJCF parser then agree (the
           latter ignores a geom's mass attribute and uses its density instead) -->
      <inertial pos="0 0 0" mass="7.6" diaginertia="0.04281333 0.12894667 0.15909333"/>
      <geom name="trunk" type="box" size="0.22 0.12 0.05" mass="0" material="trunk"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <camera name="track" mode="trackcom" pos="-0.9 -1.6 0.7" xyaxes="0.87 -0.49 0 0.2 0.35 0.91"/>

      <body name="LF_thigh" pos="0.22 0.16 0">
        <inertial pos="0 0 -0.075" mass="0.5" diaginertia="0.0013098 0.0013098 0.0000787655"/>
        <joint name="LF_HFE" class="hfe"/>
        <geom name="LF_thigh" class="thigh"/>
        <body name="LF_shank" pos="0 0 -0.15">
          <inertial pos="0 0 -0.075" mass="0.3" diaginertia="0.00072882830 0.00072882830 0.000028749249"/>
          <joint name="LF_KFE" class="kfe"/>
          <geom name="LF_shank" class="shank"/>
          <body name="LF_wheel" pos="0 0.05 -0.15">
            <inertial pos="0 0 0" mass="1.1" diaginertia="0.00169 0.00309 0.00169"/>
            <joint name="LF_WHEEL" class="wheel"/>
            <geom name="LF_wheel" class="wheel_collision"/>
            <geom class="wheel_visual"/>
            <geom type="box" size="0.05 0.021 0.008" mass="0" contype="0" conaffinity="0" material="hub"/>
            <site name="LF_wheel_center" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="RF_thigh" pos="0.22 -0.16 0">
        <inertial pos="0 0 -0.075" mass="0.5" diaginertia="0.0013098 0.0013098 0.0000787655"/>
        <joint name="RF_HFE" class="hfe"/>
        <geom name="RF_thigh" class="thigh"/>
        <body name="RF_shank" pos="0 0 -0.15">
          <inertial pos="0 0 -0.075" mass="0.3" diaginertia="0.00072882830 0.00072882830 0.000028749249"/>
          <joint name="RF_KFE" class="kfe"/>
          <geom name="RF_shank" class="shank"/>
          <body name="RF_wheel" pos="0 -0.05 -0.15">
            <inertial pos="0 0 0" mass="1.1" diaginertia="0.00169 0.00309 0.00169"/>
            <joint name="RF_WHEEL" class="wheel"/>
            <geom name="RF_wheel" class="wheel_collision"/>
            <geom class="wheel_visual"/>
            <geom type="box" size="0.05 0.021 0.008" mass="0" contype="0" conaffinity="0" material="hub"/>
            <site name="RF_wheel_center" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="LH_thigh" pos="-0.22 0.16 0">
        <inertial pos="0 0 -0.075" mass="0.5" diaginertia="0.0013098 0.0013098 0.0000787655"/>
        <joint name="LH_HFE" class="hfe"/>
        <geom name="LH_thigh" class="thigh"/>
        <body name="LH_shank" pos="0 0 -0.15">
          <inertial pos="0 0 -0.075" mass="0.3" diaginertia="0.00072882830 0.00072882830 0.000028749249"/>
          <joint name="LH_KFE" class="kfe"/>
          <geom name="LH_shank" class="shank"/>
          <body name="LH_wheel" pos="0 0.05 -0.15">
            <inertial pos="0 0 0" mass="1.1" diaginertia="0.00169 0.00309 0.00169"/>
            <joint name="LH_WHEEL" class="wheel"/>
            <geom name="LH_wheel" class="wheel_collision"/>
            <geom class="wheel_visual"/>
            <geom type="box" size="0.05 0.021 0.008" mass="0" contype="0" conaffinity="0" material="hub"/>
            <site name="LH_wheel_center" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="RH_thigh" pos="-0.22 -0.16 0">
        <inertial pos="0 0 -0.075" mass="0.5" diaginertia="0.0013098 0.0013098 0.0000787655"/>
        <joint name="RH_HFE" class="hfe"/>
        <geom name="RH_thigh" class="thigh"/>
        <body name="RH_shank" pos="0 0 -0.15">
          <inertial pos="0 0 -0.075" mass="0.3" diaginertia="0.00072882830 0.00072882830 0.000028749249"/>
          <joint name="RH_KFE" class="kfe"/>
          <geom name="RH_shank" class="shank"/>
          <body name="RH_wheel" pos="0 -0.05 -0.15">
            <inertial pos="0 0 0" mass="1.1" diaginertia="0.00169 0.00309 0.00169"/>
            <joint name="RH_WHEEL" class="wheel"/>
            <geom name="RH_wheel" class="wheel_collision"/>
            <geom class="wheel_visual"/>
            <geom type="box" size="0.05 0.021 0.008" mass="0" contype="0" conaffinity="0" material="hub"/>
            <site name="RH_wheel_center" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="LF_HFE" joint="LF_HFE" class="legowheel"/>
    <motor name="LF_KFE" joint="LF_KFE" class="legowheel"/>
    <motor name="RF_HFE" joint="RF_HFE" class="legowheel"/>
    <motor name="RF_KFE" joint="RF_KFE" class="legowheel"/>
    <motor name="LH_HFE" joint="LH_HFE" class="legowheel"/>
    <motor name="LH_KFE" joint="LH_KFE" class="legowheel"/>
    <motor name="RH_HFE" joint="RH_HFE" class="legowheel"/>
    <motor name="RH_KFE" joint="RH_KFE" class="legowheel"/>
    <motor name="LF_WHEEL" joint="LF_WHEEL" class="legowheel"/>
    <motor name="RF_WHEEL" joint="RF_WHEEL" class="legowheel"/>
    <motor name="LH_WHEEL" joint="LH_WHEEL" class="legowheel"/>
    <motor name="RH_WHEEL" joint="RH_WHEEL" class="legowheel"/>
  </actuator>

  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <velocimeter name="imu_vel" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <!-- wheel-centre pose and velocity in the world frame, read by the tire model every substep -->
    <framepos name="LF_wheel_pos" objtype="site" objname="LF_wheel_center"/>
    <frameyaxis name="LF_wheel_axle" objtype="site" objname="LF_wheel_center"/>
    <framelinvel name="LF_wheel_linvel" objtype="site" objname="LF_wheel_center"/>
    <frameangvel name="LF_wheel_angvel" objtype="site" objname="LF_wheel_center"/>
    <framepos name="RF_wheel_pos" objtype="site" objname="RF_wheel_center"/>
    <frameyaxis name="RF_wheel_axle" objtype="site" objname="RF_wheel_center"/>
    <framelinvel name="RF_wheel_linvel" objtype="site" objname="RF_wheel_center"/>
    <frameangvel name="RF_wheel_angvel" objtype="site" objname="RF_wheel_center"/>
    <framepos name="LH_wheel_pos" objtype="site" objname="LH_wheel_center"/>
    <frameyaxis name="LH_wheel_axle" objtype="site" objname="LH_wheel_center"/>
    <framelinvel name="LH_wheel_linvel" objtype="site" objname="LH_wheel_center"/>
    <frameangvel name="LH_wheel_angvel" objtype="site" objname="LH_wheel_center"/>
    <framepos name="RH_wheel_pos" objtype="site" objname="RH_wheel_center"/>
    <frameyaxis name="RH_wheel_axle" objtype="site" objname="RH_wheel_center"/>
    <framelinvel name="RH_wheel_linvel" objtype="site" objname="RH_wheel_center"/>
    <frameangvel name="RH_wheel_angvel" objtype="site" objname="RH_wheel_center"/>
  </sensor>

  <keyframe>
    <!-- default standing posture: HFE 0.6 rad, KFE -1.2 rad puts each wheel under its hip,
         wheel centre 0.2476 m below the hip, trunk centre 0.3226 m above flat ground -->
    <key name="stand"
         qpos="0 0 0.3226 1 0 0 0  0.6 -1.2 0  0.6 -1.2 0  0.6 -1.2 0  0.6 -1.2 0"
         ctrl="0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
