<!--
  MBMF point-mass task (Bansal et al., 2017, Section 6.1, Fig. 2).

  A sphere on a plane, moved by forces along x and y (two slide joints), has to go from
  the red start circle to the green goal circle around grey cylinders. Everything the
  environment's docstring (mbmf/envs/point_mass.py) states about the layout is mirrored by
  the constants there; tests check that the two agree.

  Units: metres, seconds, kilograms, newtons. The mass has no z degree of freedom, so
  gravity is irrelevant (set to zero) and the floor is drawn only (contype = conaffinity = 0):
  no floor contact, no floor friction. Obstacles and walls are static geoms that collide
  with the mass (contype = conaffinity = 1).
-->
<mujoco model="mbmf_point_mass">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" gravity="0 0 0" integrator="Euler"/>

  <visual>
    <global offwidth="1024" offheight="1024"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <default>
    <geom contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001"/>
    <default class="obstacle">
      <geom type="cylinder" rgba="0.5 0.5 0.5 1" size="0.1 0.05"/>
    </default>
    <default class="wall">
      <geom type="box" rgba="0.25 0.25 0.3 1"/>
    </default>
    <default class="marker">
      <site type="cylinder" size="0.06 0.0005"/>
    </default>
  </default>

  <worldbody>
    <light name="top_light" pos="0 0 3" dir="0 0 -1" directional="true" diffuse="0.4 0.4 0.4" specular="0 0 0" castshadow="false"/>
    <camera name="top" mode="fixed" pos="0 0 2.6" xyaxes="1 0 0 0 1 0" fovy="45"/>

    <!-- Visual-only floor: no contact, hence no floor friction. -->
    <geom name="floor" type="plane" size="1.0 1.0 0.01" pos="0 0 0" rgba="0.93 0.91 0.84 1" contype="0" conaffinity="0"/>

    <!-- Walls around the arena [-1, 1] x [-1, 1]. -->
    <geom name="wall_east" class="wall" pos="1.025 0 0.05" size="0.025 1.05 0.05"/>
    <geom name="wall_west" class="wall" pos="-1.025 0 0.05" size="0.025 1.05 0.05"/>
    <geom name="wall_north" class="wall" pos="0 1.025 0.05" size="1.05 0.025 0.05"/>
    <geom name="wall_south" class="wall" pos="0 -1.025 0.05" size="1.05 0.025 0.05"/>

    <!-- Obstacles (grey cylinders): centre x y, radius. Keep in sync with POINT_MASS_OBSTACLES. -->
    <geom name="obstacle_0" class="obstacle" pos="-0.42 0 0.05" size="0.12 0.05"/>
    <geom name="obstacle_1" class="obstacle" pos="0.1 0.3 0.05" size="0.14 0.05"/>
    <geom name="obstacle_2" class="obstacle" pos="0.15 -0.32 0.05" size="0.12 0.05"/>

    <!-- Start (red) and goal (green) circles: sites, drawn only, never in contact. -->
    <site name="start" class="marker" pos="-0.65 0 0.0005" rgba="0.9 0.1 0.1 1"/>
    <site name="goal" class="marker" pos="0.65 0 0.0005" rgba="0.1 0.8 0.1 1"/>

    <!-- The point mass: a sphere on two slide joints (x, y), damped so it does not glide forever. -->
    <body name="mass" pos="0 0 0.05">
      <joint name="slide_x" type="slide" axis="1 0 0" damping="2" limited="false"/>
      <joint name="slide_y" type="slide" axis="0 1 0" damping="2" limited="false"/>
      <geom name="mass" type="sphere" size="0.05" mass="1" rgba="0.15 0.35 0.85 1"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="force_x" joint="slide_x" gear="3" ctrlrange="-1 1"/>
    <motor name="force_y" joint="slide_y" gear="3" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
