<!-- A fixed base with a turnable knob on a vertical hinge (q = 0 off, q > 0 turned counter-clockwise). -->
<mujoco model="knob">
  <worldbody>
    <body>
      <body name="object">
        <geom name="base" type="cylinder" pos="0 0 0.005" size="0.04 0.005" rgba="0.2 0.2 0.2 1" group="0"/>
        <body name="knob" pos="0 0 0.01">
          <inertial pos="0 0 0.03" mass="0.1" diaginertia="0.0002 0.0002 0.0002"/>
          <joint name="hinge" type="hinge" axis="0 0 1" range="-0.2 2.2" limited="true" damping="0.2" frictionloss="0.15" armature="0.001"/>
          <geom name="stem" type="cylinder" pos="0 0 0.012" size="0.012 0.01" rgba="0.6 0.6 0.6 1" group="0"/>
          <geom name="bar" type="box" pos="0 0 0.037" size="0.045 0.01 0.015" rgba="0.9 0.1 0.1 1" group="0" friction="1.5 0.01 0.001"/>
          <site name="grip_site" pos="0 0 0.037" size="0.005" rgba="0 0 0 0"/>
        </body>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.06" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.045 0 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
