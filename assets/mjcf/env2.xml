<mujoco model="env2">
  <!-- env2: L-shaped room (3 x 3 m minus the north-east quadrant), six wall colours. Start in the north-west arm, target at the end of the south-east arm. -->
  <include file="waffle.xml"/>
  <compiler angle="degree"/>
  <!-- Control period 0.2 s = 4 substeps of 50 ms (implicitfast integrates the actuator
       damping stably). Contacts are off: crashes are detected geometrically. -->
  <option timestep="0.05" integrator="implicitfast" gravity="0 0 0">
    <flag contact="disable"/>
  </option>
  <visual><headlight ambient="0.4 0.4 0.4"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.55 0.55" rgb2="0.5 0.5 0.5" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="6 6" rgba="0.55 0.55 0.55 1"/>
    <material name="wall_red" rgba="0.8 0.15 0.15 1"/>
    <material name="wall_green" rgba="0.15 0.7 0.2 1"/>
    <material name="wall_blue" rgba="0.15 0.25 0.85 1"/>
    <material name="wall_yellow" rgba="0.9 0.8 0.1 1"/>
    <material name="wall_purple" rgba="0.6 0.2 0.7 1"/>
    <material name="wall_cyan" rgba="0.1 0.7 0.75 1"/>
  </asset>
  <worldbody>
    <light name="ceiling" pos="0 0 3" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" group="1" contype="0" conaffinity="0"/>
    <geom name="wall_south" type="box" pos="0 -1.55 0.25" size="1.6 0.05 0.25" material="wall_red" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_west" type="box" pos="-1.55 0 0.25" size="0.05 1.6 0.25" material="wall_green" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_north" type="box" pos="-0.75 1.55 0.25" size="0.85 0.05 0.25" material="wall_blue" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_inner_east" type="box" pos="0.05 0.75 0.25" size="0.05 0.85 0.25" material="wall_yellow" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_inner_north" type="box" pos="0.75 0.05 0.25" size="0.85 0.05 0.25" material="wall_purple" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_east" type="box" pos="1.55 -0.75 0.25" size="0.05 0.85 0.25" material="wall_cyan" group="0" contype="0" conaffinity="0"/>
    <site name="start" type="box" pos="-0.8 0.8 0.002" size="0.4 0.4 0.001" rgba="0 0.8 0 0.3" group="4"/>
    <site name="target" type="cylinder" pos="0.9 -0.8 0.002" size="0.2 0.001" rgba="0.9 0.1 0.1 0.4" group="4"/>
  </worldbody>
</mujoco>
