<!-- A flat plate with a low rim (free body). Origin at its bottom centre. -->
<mujoco model="plate">
  <worldbody>
    <body>
      <body name="object">
        <geom name="disk" type="cylinder" pos="0 0 0.004" size="0.075 0.004" density="3000" rgba="0.95 0.95 0.95 1" group="0"/>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.008" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.075 0 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
