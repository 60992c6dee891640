<!-- CALVIN's sliding door: a panel on a rail along y (q > 0 moves it to the robot's left) with a post to grasp. -->
<mujoco model="slider">
  <worldbody>
    <body>
      <body name="object">
        <geom name="rail" type="box" pos="0 0 0.006" size="0.03 0.22 0.006" rgba="0.35 0.35 0.35 1" group="0"/>
        <geom name="stop_l" type="box" pos="0 0.215 0.03" size="0.03 0.005 0.02" rgba="0.35 0.35 0.35 1" group="0"/>
        <geom name="stop_r" type="box" pos="0 -0.215 0.03" size="0.03 0.005 0.02" rgba="0.35 0.35 0.35 1" group="0"/>
        <body name="panel" pos="0 0 0.013">
          <inertial pos="0 0 0.04" mass="0.4" diaginertia="0.001 0.001 0.001"/>
          <joint name="slide" type="slide" axis="0 1 0" range="-0.14 0.14" limited="true" damping="8" frictionloss="1" armature="0.01"/>
          <geom name="panel" type="box" pos="0 0 0.035" size="0.015 0.065 0.035" rgba="0.2 0.45 0.7 1" group="0"/>
          <geom name="post" type="box" pos="0 0 0.09" size="0.012 0.012 0.02" rgba="0.9 0.9 0.9 1" group="0" friction="1.5 0.01 0.001"/>
          <site name="grip_site" pos="0 0 0.095" size="0.005" rgba="0 0 0 0"/>
        </body>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.125" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.03 0.22 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
