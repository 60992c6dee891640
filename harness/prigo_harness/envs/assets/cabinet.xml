<!-- A fixed cabinet with one drawer on a slide joint (q = 0 closed, q > 0 open towards the robot).
     Origin: centre of the cabinet's footprint on the table. The front faces -x (the robot). -->
<mujoco model="cabinet">
  <worldbody>
    <body>
      <body name="object">
        <geom name="floor" type="box" pos="0 0 0.005" size="0.1 0.12 0.005" rgba="0.55 0.35 0.2 1" group="0"/>
        <geom name="roof" type="box" pos="0 0 0.135" size="0.1 0.12 0.005" rgba="0.55 0.35 0.2 1" group="0"/>
        <geom name="left" type="box" pos="0 0.115 0.07" size="0.1 0.005 0.06" rgba="0.55 0.35 0.2 1" group="0"/>
        <geom name="right" type="box" pos="0 -0.115 0.07" size="0.1 0.005 0.06" rgba="0.55 0.35 0.2 1" group="0"/>
        <geom name="back" type="box" pos="0.095 0 0.07" size="0.005 0.11 0.06" rgba="0.55 0.35 0.2 1" group="0"/>
        <body name="drawer" pos="0 0 0.011">
          <inertial pos="0 0 0.03" mass="0.5" diaginertia="0.003 0.003 0.003"/>
          <!-- Damping and friction loss keep the drawer where the robot leaves it. -->
          <joint name="slide" type="slide" axis="-1 0 0" range="0 0.16" limited="true" damping="8" frictionloss="1" armature="0.01"/>
          <geom name="d_floor" type="box" pos="0 0 0.004" size="0.085 0.1 0.004" rgba="0.8 0.6 0.4 1" group="0"/>
          <geom name="d_left" type="box" pos="0 0.1 0.03" size="0.085 0.004 0.026" rgba="0.8 0.6 0.4 1" group="0"/>
          <geom name="d_right" type="box" pos="0 -0.1 0.03" size="0.085 0.004 0.026" rgba="0.8 0.6 0.4 1" group="0"/>
          <geom name="d_back" type="box" pos="0.081 0 0.03" size="0.004 0.1 0.026" rgba="0.8 0.6 0.4 1" group="0"/>
          <geom name="d_front" type="box" pos="-0.095 0 0.055" size="0.005 0.105 0.055" rgba="0.8 0.6 0.4 1" group="0"/>
          <geom name="post_l" type="box" pos="-0.1425 0.045 0.06" size="0.0425 0.006 0.006" rgba="0.3 0.3 0.3 1" group="0"/>
          <geom name="post_r" type="box" pos="-0.1425 -0.045 0.06" size="0.0425 0.006 0.006" rgba="0.3 0.3 0.3 1" group="0"/>
          <geom name="handle" type="box" pos="-0.185 0 0.06" size="0.008 0.055 0.008" rgba="0.3 0.3 0.3 1" group="0" friction="1.5 0.01 0.001"/>
          <site name="handle_site" pos="-0.185 0 0.06" size="0.005" rgba="0 0 0 0"/>
          <site name="inside_site" pos="0 0 0.01" size="0.005" rgba="0 0 0 0"/>
        </body>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.14" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.1 0.12 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
