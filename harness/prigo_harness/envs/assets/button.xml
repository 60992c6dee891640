<!-- A fixed box with a spring-loaded push button on a vertical slide joint (q < 0 while pressed). -->
<mujoco model="button">
  <worldbody>
    <body>
      <body name="object">
        <geom name="base" type="box" pos="0 0 0.015" size="0.035 0.035 0.015" rgba="0.25 0.25 0.3 1" group="0"/>
        <body name="cap" pos="0 0 0.03">
          <inertial pos="0 0 0.008" mass="0.05" diaginertia="0.00002 0.00002 0.00002"/>
          <joint name="press" type="slide" axis="0 0 1" range="-0.012 0" limited="true" stiffness="300" springref="0" damping="3" armature="0.01"/>
          <geom name="cap" type="cylinder" pos="0 0 0.008" size="0.022 0.008" rgba="0.9 0.2 0.2 1" group="0"/>
        </body>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.046" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.035 0.035 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
