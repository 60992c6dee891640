<!-- A lamp whose bulb the environment colours yellow while the light is on (visual only). -->
<mujoco model="lamp">
  <worldbody>
    <body>
      <body name="object">
        <geom name="pole" type="cylinder" pos="0 0 0.04" size="0.008 0.04" rgba="0.3 0.3 0.3 1" group="0"/>
        <geom name="bulb" type="sphere" pos="0 0 0.095" size="0.02" rgba="0.4 0.4 0.4 1" group="1" contype="0" conaffinity="0"/>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.115" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.02 0 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
