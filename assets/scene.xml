<mujoco model="landmark_scene">
  <include file="quadrotor.xml"/>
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
    <default class="landmark">
      <default class="landmark_visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
      <default class="landmark_collision">
        <geom group="3"/>
      </default>
    </default>
  </default>

  <asset>
    <texture type="2d" colorspace="auto" name="ground" builtin="checker" rgb1="0.42 0.5 0.36" rgb2="0.36 0.44 0.31" width="512" height="512"/>
    <material name="ground" texture="ground" texrepeat="0.5 0.5" texuniform="true"/>
    <material name="crate" rgba="0.62 0.42 0.22 1"/>
    <material name="barrel" rgba="0.15 0.35 0.7 1"/>
    <material name="cone" rgba="0.95 0.45 0.05 1"/>
    <material name="rock" rgba="0.5 0.5 0.47 1"/>
    <material name="tyre" rgba="0.12 0.12 0.12 1"/>
    <material name="bucket" rgba="0.2 0.65 0.3 1"/>
    <mesh name="crate" content_type="model/stl" file="crate.stl" inertia="exact"/>
    <mesh name="barrel" content_type="model/stl" file="barrel.stl" inertia="exact"/>
    <mesh name="cone" content_type="model/stl" file="cone.stl" inertia="exact"/>
    <mesh name="rock" content_type="model/stl" file="rock.stl" inertia="exact"/>
    <mesh name="tyre" content_type="model/stl" file="tyre.stl" inertia="exact"/>
    <mesh name="bucket" content_type="model/stl" file="bucket.stl" inertia="exact"/>
  </asset>

  <worldbody>
    <geom name="floor" size="80 80 0.1" type="plane" material="ground"/>
    <light name="sun" castshadow="false" pos="0 0 30" dir="0.282216 0.188144 -0.940721" diffuse="0.8 0.8 0.8" type="directional"/>
    <body name="landmark_0" pos="-3 2 0" mocap="true">
      <geom name="landmark_0_visual" class="landmark_visual" pos="0 0 -1.249e-15" quat="1 0 0 0" type="mesh" material="crate" mesh="crate"/>
      <geom name="landmark_0_collision" class="landmark_collision" pos="0 0 -1.249e-15" quat="1 0 0 0" type="mesh" mesh="crate"/>
    </body>
    <body name="landmark_1" pos="0 3 0" mocap="true">
      <geom name="landmark_1_visual" class="landmark_visual" type="mesh" material="barrel" mesh="barrel"/>
      <geom name="landmark_1_collision" class="landmark_collision" type="mesh" mesh="barrel"/>
    </body>
    <body name="landmark_2" pos="3 2 0" mocap="true">
      <geom name="landmark_2_visual" class="landmark_visual" type="mesh" material="cone" mesh="cone"/>
      <geom name="landmark_2_collision" class="landmark_collision" type="mesh" mesh="cone"/>
    </body>
    <body name="landmark_3" pos="-3 -2 0" mocap="true">
      <geom name="landmark_3_visual" class="landmark_visual" pos="-8.84709e-17 -1.12757e-16 -7.63278e-16" quat="1 0 0 0" type="mesh" material="rock" mesh="rock"/>
      <geom name="landmark_3_collision" class="landmark_collision" pos="-8.84709e-17 -1.12757e-16 -7.63278e-16" quat="1 0 0 0" type="mesh" mesh="rock"/>
    </body>
    <body name="landmark_4" pos="0 -3 0" mocap="true">
      <geom name="landmark_4_visual" class="landmark_visual" pos="0 0 -5.82867e-16" quat="1 0 0 0" type="mesh" material="tyre" mesh="tyre"/>
      <geom name="landmark_4_collision" class="landmark_collision" pos="0 0 -5.82867e-16" quat="1 0 0 0" type="mesh" mesh="tyre"/>
    </body>
    <body name="landmark_5" pos="3 -2 0" mocap="true">
      <geom name="landmark_5_visual" class="landmark_visual" type="mesh" material="bucket" mesh="bucket"/>
      <geom name="landmark_5_collision" class="landmark_collision" type="mesh" mesh="bucket"/>
    </body>
  </worldbody>
</mujoco>
