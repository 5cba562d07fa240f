<mujoco model="quadrotor">
  <compiler angle="radian" meshdir="meshes"/>

  <option timestep="0.01">
    <flag contact="disable"/>
  </option>

  <statistic extent="12" center="0 0 0"/>

  <visual>
    <global offwidth="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <map znear="0.00416667" zfar="16.6667"/>
  </visual>

  <default>
    <default class="quadrotor">
      <default class="quadrotor_visual">
        <geom contype="0" conaffinity="0" group="1" rgba="0.85 0.1 0.1 1"/>
      </default>
      <default class="quadrotor_collision">
        <geom group="3"/>
      </default>
    </default>
  </default>

  <asset>
    <mesh name="quadrotor" content_type="model/stl" file="quadrotor.stl"/>
  </asset>

  <worldbody>
    <body name="quadrotor" pos="0 0 6" mocap="true">
      <geom name="quadrotor_visual" class="quadrotor_visual" pos="0 0 -4.02456e-16" quat="1 0 0 0" type="mesh" mesh="quadrotor"/>
      <geom name="quadrotor_collision" class="quadrotor_collision" pos="0 0 -4.02456e-16" quat="1 0 0 0" type="mesh" mesh="quadrotor"/>
      <camera name="downward" fovy="36.8699"/>
      <camera name="chase" quat="0.943628 0.331007 0 0" pos="0 -8 10" mode="track" fovy="60"/>
    </body>
  </worldbody>
</mujoco>
