<!-- An open box basket (free, heavy). Origin at its bottom centre. -->
<mujoco model="basket">
  <worldbody>
    <body>
      <body name="object">
        <geom name="floor" type="box" pos="0 0 0.004" size="0.085 0.085 0.004" density="3000" rgba="0.6 0.45 0.25 1" group="0"/>
        <geom name="w1" type="box" pos="0.082 0 0.03" size="0.004 0.085 0.03" density="3000" rgba="0.6 0.45 0.25 1" group="0"/>
        <geom name="w2" type="box" pos="-0.082 0 0.03" size="0.004 0.085 0.03" density="3000" rgba="0.6 0.45 0.25 1" group="0"/>
        <geom name="w3" type="box" pos="0 0.082 0.03" size="0.085 0.004 0.03" density="3000" rgba="0.6 0.45 0.25 1" group="0"/>
        <geom name="w4" type="box" pos="0 -0.082 0.03" size="0.085 0.004 0.03" density="3000" rgba="0.6 0.45 0.25 1" group="0"/>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.06" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.085 0.085 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
