<!-- A fixed housing with a spring-loaded push button on a vertical slide joint (q < 0 while pressed).
     The cap sits in a hole of the housing so that it never touches it (a welded housing and a
     moving child body are not filtered by MuJoCo's parent-child rule). -->
<mujoco model="button">
  <worldbody>
    <body>
      <body name="object">
        <geom name="floor" type="box" pos="0 0 0.002" size="0.045 0.045 0.002" rgba="0.25 0.25 0.3 1" group="0"/>
        <geom name="wall1" type="box" pos="0.04 0 0.015" size="0.005 0.045 0.015" rgba="0.25 0.25 0.3 1" group="0"/>
        <geom name="wall2" type="box" pos="-0.04 0 0.015" size="0.005 0.045 0.015" rgba="0.25 0.25 0.3 1" group="0"/>
        <geom name="wall3" type="box" pos="0 0.04 0.015" size="0.035 0.005 0.015" rgba="0.25 0.25 0.3 1" group="0"/>
        <geom name="wall4" type="box" pos="0 -0.04 0.015" size="0.035 0.005 0.015" rgba="0.25 0.25 0.3 1" group="0"/>
        <body name="cap" pos="0 0 0.026">
          <inertial pos="0 0 0" mass="0.05" diaginertia="0.00002 0.00002 0.00002"/>
          <joint name="press" type="slide" axis="0 0 1" range="-0.011 0" limited="true" stiffness="300" springref="0.006" damping="2" armature="0.01"/>
          <geom name="cap" type="box" pos="0 0 0" size="0.03 0.03 0.01" rgba="0.9 0.2 0.2 1" group="0"/>
        </body>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.036" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.045 0.045 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
