<mujoco model="env4">
  <!-- env4: lab-like 4 x 3 m room: a partition wall with a 0.9 m doorway, two desks, a cabinet and a bin. Start in the west half, target in the east half. -->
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
    <material name="paint" rgba="0.85 0.85 0.8 1"/>
    <material name="partition" rgba="0.6 0.65 0.75 1"/>
    <material name="wood" rgba="0.55 0.35 0.2 1"/>
    <material name="metal" rgba="0.4 0.42 0.45 1"/>
    <material name="bin" rgba="0.2 0.5 0.3 1"/>
  </asset>
  <worldbody>
    <light name="ceiling" pos="0 0 3" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" group="1" contype="0" conaffinity="0"/>
    <geom name="wall_east" type="box" pos="2.05 0 0.25" size="0.05 1.6 0.25" material="paint" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_north" type="box" pos="0 1.55 0.25" size="2.1 0.05 0.25" material="paint" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_west" type="box" pos="-2.05 0 0.25" size="0.05 1.6 0.25" material="paint" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_south" type="box" pos="0 -1.55 0.25" size="2.1 0.05 0.25" material="paint" group="0" contype="0" conaffinity="0"/>
    <geom name="partition_south" type="box" pos="0 -0.95 0.25" size="0.05 0.55 0.25" material="partition" group="0" contype="0" conaffinity="0"/>
    <geom name="partition_north" type="box" pos="0 1.0 0.25" size="0.05 0.5 0.25" material="partition" group="0" contype="0" conaffinity="0"/>
    <geom name="desk_1" type="box" pos="-1.5 1.1 0.37" size="0.45 0.35 0.37" material="wood" group="0" contype="0" conaffinity="0"/>
    <geom name="desk_2" type="box" pos="1.45 1.15 0.37" size="0.5 0.3 0.37" material="wood" group="0" contype="0" conaffinity="0"/>
    <geom name="cabinet" type="box" pos="1.75 -1.25 0.5" size="0.2 0.2 0.5" material="metal" group="0" contype="0" conaffinity="0"/>
    <geom name="bin" type="box" pos="-1.7 -1.2 0.2" size="0.15 0.15 0.2" material="bin" group="0" contype="0" conaffinity="0"/>
    <site name="start" type="box" pos="-1.2 -0.2 0.002" size="0.3 0.4 0.001" rgba="0 0.8 0 0.3" group="4"/>
    <site name="target" type="cylinder" pos="1.2 -0.2 0.002" size="0.2 0.001" rgba="0.9 0.1 0.1 0.4" group="4"/>
  </worldbody>
</mujoco>
