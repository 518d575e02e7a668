<!-- The 16 ft x 14 ft arena of the paper's real-robot experiment (world frame at the arena centre).

mjx_isli/scene.py sizes the floor and walls from cfg.arena, sets the timestep and solver options from
cfg.mjx and attaches N + 1 robots from turbopi.xml. Walls are planes (the cheapest MJX collision);
the floor is visual only (the robots move on planar joints and never touch it). Role materials:
leader green, prober red, followers yellow; the renderer recolours geoms robot{i}_chassis per episode.
-->
<mujoco model="isli_arena">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" iterations="4" ls_iterations="4" integrator="Euler" cone="pyramidal">
    <flag eulerdamp="disable"/>
  </option>
  <visual>
    <global offwidth="1280" offheight="960"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <quality shadowsize="4096"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.30 0.32 0.36" rgb2="0.26 0.28 0.31"
             width="512" height="512"/>
    <material name="floor" texture="grid" texrepeat="8 7" reflectance="0.05"/>
    <material name="wall" rgba="0.75 0.75 0.78 1"/>
    <material name="leader" rgba="0.10 0.80 0.20 1"/>
    <material name="prober" rgba="0.90 0.12 0.10 1"/>
    <material name="follower" rgba="0.95 0.80 0.10 1"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <light name="fill" pos="-3 -3 4" dir="1 1 -1.2" diffuse="0.25 0.25 0.25" castshadow="false"/>
    <camera name="top" pos="0 0 6.0" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <camera name="perspective" pos="0 -5.2 4.3" xyaxes="1 0 0 0 0.637 0.771" fovy="50"/>
    <geom name="floor" type="plane" size="2.4384 2.1336 0.05" material="floor" contype="0" conaffinity="0"/>
    <!-- walls: planes facing inward; scene.py moves them to the arena edges -->
    <geom name="wall_px" type="plane" pos="2.4384 0 0.1" zaxis="-1 0 0" size="0.1 2.1336 0.05"
          material="wall" contype="2" conaffinity="0" condim="1" priority="1"/>
    <geom name="wall_nx" type="plane" pos="-2.4384 0 0.1" zaxis="1 0 0" size="0.1 2.1336 0.05"
          material="wall" contype="2" conaffinity="0" condim="1" priority="1"/>
    <geom name="wall_py" type="plane" pos="0 2.1336 0.1" zaxis="0 -1 0" size="2.4384 0.1 0.05"
          material="wall" contype="2" conaffinity="0" condim="1" priority="1"/>
    <geom name="wall_ny" type="plane" pos="0 -2.1336 0.1" zaxis="0 1 0" size="2.4384 0.1 0.05"
          material="wall" contype="2" conaffinity="0" condim="1" priority="1"/>
  </worldbody>
</mujoco>
