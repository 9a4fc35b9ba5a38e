<!-- TurtleBot3 Waffle-like differential-drive robot.

  Facts: footprint 0.281 x 0.306 m, height 0.141 m, mass 1.8 kg, wheel radius 0.033 m,
  wheel separation 0.287 m, max 0.26 m/s and 1.82 rad/s.

  The base is contact-free and planar (slide x, slide y, hinge yaw) and driven through
  velocity actuators by the diff-drive kinematics in rsprior_jax.sim.robot: commanded
  (v, w) -> wheel speeds (clipped to the motors' limit) -> base (v, w). Wheels and casters
  are kept as visual geoms; crashes are detected geometrically from the footprint, so no
  contact is ever computed. The body frame origin is the centre of the wheel axle
  (TurtleBot3's base_footprint); x points forward, y left.

  Include it from an arena with <include file="waffle.xml"/>. Names used by the code:
  body "waffle", joints "base_x" "base_y" "base_yaw", sites "lidar" "camera" "footprint".
-->
<mujoco model="waffle">
  <default>
    <default class="waffle">
      <geom group="3" contype="0" conaffinity="0" density="0"/>
    </default>
  </default>

  <asset>
    <material name="waffle_dark" rgba="0.15 0.15 0.17 1"/>
    <material name="waffle_plate" rgba="0.35 0.35 0.38 1"/>
    <material name="waffle_wheel" rgba="0.05 0.05 0.05 1"/>
    <material name="waffle_sensor" rgba="0.1 0.3 0.8 1"/>
  </asset>

  <worldbody>
    <body name="waffle" pos="0 0 0" childclass="waffle">
      <joint name="base_x" type="slide" axis="1 0 0" limited="false"/>
      <joint name="base_y" type="slide" axis="0 1 0" limited="false"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" limited="false"/>
      <!-- Box inertia of the chassis (1.8 kg, 0.281 x 0.306 x 0.141 m), placed on the axle
           so the planar joints do not couple. -->
      <inertial pos="0 0 0.07" mass="1.8" diaginertia="0.01703 0.01483 0.02589"/>
      <geom name="chassis" type="box" pos="-0.064 0 0.0805" size="0.1405 0.153 0.0705" material="waffle_plate"/>
      <geom name="wheel_left" type="cylinder" pos="0 0.1435 0.033" euler="90 0 0" size="0.033 0.009" material="waffle_wheel"/>
      <geom name="wheel_right" type="cylinder" pos="0 -0.1435 0.033" euler="90 0 0" size="0.033 0.009" material="waffle_wheel"/>
      <geom name="caster_left" type="sphere" pos="-0.177 0.064 0.005" size="0.005" material="waffle_dark"/>
      <geom name="caster_right" type="sphere" pos="-0.177 -0.064 0.005" size="0.005" material="waffle_dark"/>
      <geom name="lds" type="box" pos="-0.064 0 0.161" size="0.035 0.035 0.01" material="waffle_sensor"/>
      <geom name="camera_housing" type="box" pos="0.064 0 0.111" size="0.01 0.045 0.012" material="waffle_sensor"/>
      <!-- Footprint rectangle used for crash detection (half sizes in size[0:2]). -->
      <site name="footprint" type="box" pos="-0.064 0 0.001" size="0.1405 0.153 0.001" rgba="1 0.5 0 0.3" group="4"/>
      <site name="lidar" pos="-0.064 0 0.172" size="0.01" group="4"/>
      <site name="camera" pos="0.076 0 0.111" size="0.01" group="4"/>
    </body>
  </worldbody>

  <actuator>
    <!-- kv: mass (or yaw inertia) / 0.05 s, so the base follows a command with a 50 ms lag. -->
    <velocity name="drive_x" joint="base_x" kv="36" ctrlrange="-0.3 0.3" ctrllimited="true"/>
    <velocity name="drive_y" joint="base_y" kv="36" ctrlrange="-0.3 0.3" ctrllimited="true"/>
    <velocity name="drive_yaw" joint="base_yaw" kv="0.518" ctrlrange="-2 2" ctrllimited="true"/>
  </actuator>
</mujoco>
