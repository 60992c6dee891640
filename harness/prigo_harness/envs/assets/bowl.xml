<!-- A bowl: a disk with a ring of 16 wall segments (free body). Origin at its bottom centre. -->
<mujoco model="bowl">
  <worldbody>
    <body>
      <body name="object">
        <geom name="base" type="cylinder" pos="0 0 0.004" size="0.05 0.004" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w0" type="box" pos="0.05000 0.00000 0.022" quat="1.000000 0 0 0.000000" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w1" type="box" pos="0.04619 0.01913 0.022" quat="0.980785 0 0 0.195090" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w2" type="box" pos="0.03536 0.03536 0.022" quat="0.923880 0 0 0.382683" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w3" type="box" pos="0.01913 0.04619 0.022" quat="0.831470 0 0 0.555570" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w4" type="box" pos="0.00000 0.05000 0.022" quat="0.707107 0 0 0.707107" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w5" type="box" pos="-0.01913 0.04619 0.022" quat="0.555570 0 0 0.831470" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w6" type="box" pos="-0.03536 0.03536 0.022" quat="0.382683 0 0 0.923880" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w7" type="box" pos="-0.04619 0.01913 0.022" quat="0.195090 0 0 0.980785" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w8" type="box" pos="-0.05000 0.00000 0.022" quat="0.000000 0 0 1.000000" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w9" type="box" pos="-0.04619 -0.01913 0.022" quat="-0.195090 0 0 0.980785" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w10" type="box" pos="-0.03536 -0.03536 0.022" quat="-0.382683 0 0 0.923880" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w11" type="box" pos="-0.01913 -0.04619 0.022" quat="-0.555570 0 0 0.831470" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w12" type="box" pos="-0.00000 -0.05000 0.022" quat="-0.707107 0 0 0.707107" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w13" type="box" pos="0.01913 -0.04619 0.022" quat="-0.831470 0 0 0.555570" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w14" type="box" pos="0.03536 -0.03536 0.022" quat="-0.923880 0 0 0.382683" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
        <geom name="w15" type="box" pos="0.04619 -0.01913 0.022" quat="-0.980785 0 0 0.195090" size="0.004 0.0105 0.018" rgba="0.85 0.85 0.9 1" group="0"/>
      </body>
      <site name="bottom_site" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>
      <site name="top_site" pos="0 0 0.04" size="0.005" rgba="0 0 0 0"/>
      <site name="horizontal_radius_site" pos="0.055 0 0" size="0.005" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
