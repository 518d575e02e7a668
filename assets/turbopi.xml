<!-- TurboPi-like mecanum robot: one robot template, attached N + 1 times by mjx_isli/scene.py.

Geometry: Hiwonder SDK HiwonderSDK/mecanum.py, MecanumChassis(a=67, b=59, wheel_diameter=65) in mm,
read as half wheelbase 0.067 m, half track 0.059 m, wheel radius 0.0325 m. Chassis mass is not
published: 0.9 kg here is a placeholder that scene.py overwrites with cfg.mjx.robot_mass (inertia
scaled with it). Motion model (docs/MECANUM.md): the chassis moves on planar joints (slide x, slide y
in the world frame, hinge yaw); wheel-floor traction is the drive force computed by the backend and
applied through the motors fx, fy; floor friction limits that force (|F| <= mu m g) and resists yaw
through the yaw joint's frictionloss (mu m g r, set by scene.py). The bumper capsule is the only
colliding geom between robots, the
wall_guard sphere the only one against walls; everything else is visual (contype = conaffinity = 0).
-->
<mujoco model="turbopi">
  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>
  <asset>
    <material name="follower" rgba="0.95 0.80 0.10 1"/>
    <material name="wheel" rgba="0.12 0.12 0.12 1"/>
    <material name="roller" rgba="0.55 0.55 0.58 1"/>
    <material name="board" rgba="0.10 0.35 0.20 1"/>
  </asset>
  <worldbody>
    <body name="base" pos="0 0 0.0325">
      <!-- box-like inertia of a 0.19 x 0.17 x 0.06 m body of 0.9 kg; scaled by scene.py -->
      <inertial pos="0 0 0.01" mass="0.9" diaginertia="0.00244 0.00298 0.004875"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" frictionloss="0.63"/>
      <!-- stadium footprint 0.19 m (x) by 0.14 m (y, the wheels outer faces); the flat 5 cm sides give
           off-centre pushes a lever -->
      <geom name="bumper" type="capsule" fromto="-0.025 0 0.03 0.025 0 0.03" size="0.07"
            contype="1" conaffinity="1" condim="3" friction="0.5 0.005 0.0001" group="3"
            rgba="0.9 0.9 0.9 0.3"/>
      <!-- wall guard: the footprint's bounding circle (0.095 m), the only geom that meets the walls;
           sphere-plane is one contact where capsule-plane is two -->
      <geom name="wall_guard" type="sphere" size="0.095" pos="0 0 0.03" contype="0" conaffinity="2"
            condim="1" group="3" rgba="0.9 0.9 0.9 0.1"/>
      <geom name="chassis" class="visual" type="box" size="0.090 0.047 0.018" pos="0 0 0.035"
            material="follower"/>
      <geom name="board" class="visual" type="box" size="0.045 0.035 0.006" pos="-0.01 0 0.059"
            material="board"/>
      <geom name="nose" class="visual" type="box" size="0.010 0.030 0.010" pos="0.085 0 0.058"
            material="follower"/>
      <geom name="wheel_fl" class="visual" type="cylinder" size="0.0325 0.0125" pos="0.067 0.059 0"
            zaxis="0 1 0" material="wheel"/>
      <geom name="wheel_fr" class="visual" type="cylinder" size="0.0325 0.0125" pos="0.067 -0.059 0"
            zaxis="0 1 0" material="wheel"/>
      <geom name="wheel_rl" class="visual" type="cylinder" size="0.0325 0.0125" pos="-0.067 0.059 0"
            zaxis="0 1 0" material="wheel"/>
      <geom name="wheel_rr" class="visual" type="cylinder" size="0.0325 0.0125" pos="-0.067 -0.059 0"
            zaxis="0 1 0" material="wheel"/>
      <geom name="hub_fl" class="visual" type="cylinder" size="0.018 0.0135" pos="0.067 0.059 0"
            zaxis="0 1 0" material="roller"/>
      <geom name="hub_fr" class="visual" type="cylinder" size="0.018 0.0135" pos="0.067 -0.059 0"
            zaxis="0 1 0" material="roller"/>
      <geom name="hub_rl" class="visual" type="cylinder" size="0.018 0.0135" pos="-0.067 0.059 0"
            zaxis="0 1 0" material="roller"/>
      <geom name="hub_rr" class="visual" type="cylinder" size="0.018 0.0135" pos="-0.067 -0.059 0"
            zaxis="0 1 0" material="roller"/>
    </body>
  </worldbody>
  <actuator>
    <!-- world-frame drive force, N; the backend computes it (saturation, friction limit) -->
    <motor name="fx" joint="x" gear="1"/>
    <motor name="fy" joint="y" gear="1"/>
    <!-- commanded-velocity integrators (act = v_ref, m/s; ctrl = commanded acceleration, m/s^2);
         zero gain: they exert no force, they hold the velocity servo's reference in mjData.act -->
    <general name="vx_ref" joint="x" dyntype="integrator" gainprm="0" biastype="none"
             actlimited="true" actrange="-0.5 0.5"/>
    <general name="vy_ref" joint="y" dyntype="integrator" gainprm="0" biastype="none"
             actlimited="true" actrange="-0.5 0.5"/>
  </actuator>
</mujoco>
