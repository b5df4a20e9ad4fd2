<!--
  MBMF arm-push task (Bansal et al. 2017, Section 6.1, Figure 4); see mbmf/envs/arm_push.py,
  whose constants mirror this file (the tests check that they agree).

  An under-actuated planar 3-DoF arm on a table, seen from above. Three hinge joints about the
  vertical (z) axis; the links lie in the table plane (z = 0.05 m); q = 0 is the arm stretched
  along +x. The shoulder and the elbow are driven by torque motors; the wrist is passive (viscous
  damping and a weak centring spring, no actuator). The arm pushes the red box straight "up"
  (+y in the top view) from (1.5, 0.2) to the green goal marker at (1.5, 1.2).

  The table is drawn only. Its dry friction on the box is modelled by `frictionloss` on the box's
  planar joints (slide x, slide y, hinge z): no z degree of freedom, so gravity plays no role
  (set to zero), the box cannot hop or tip, and it stops as soon as it is no longer pushed
  (2.5 N of Coulomb friction on a 0.5 kg box, i.e. mu = 0.5).

  Collision bits (contype / conaffinity): box 2 / 4, arm links 4 / 0, everything else 0 / 0,
  so the only contacts are arm-box (the arm never collides with itself).
-->
<mujoco model="mbmf_arm_push">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" gravity="0 0 0" integrator="implicitfast"/>

  <visual>
    <global offwidth="1024" offheight="1024"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.55 0.55 0.55" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
  </visual>

  <default>
    <geom condim="3" solref="0.01 1" solimp="0.95 0.99 0.001" contype="0" conaffinity="0"/>
    <default class="link">
      <geom type="capsule" size="0.04" contype="4" conaffinity="0" friction="0.5 0.005 0.0001"
            rgba="0.25 0.45 0.8 1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.9 0.9 0.87" rgb2="0.82 0.82 0.79"/>
    <material name="table" texture="grid" texrepeat="9 9"/>
  </asset>

  <worldbody>
    <camera name="top" pos="1.0 0.05 4.0" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <geom name="table" type="plane" size="1.8 1.8 0.1" pos="1.0 0.05 0" material="table"/>
    <geom name="base" type="cylinder" size="0.09 0.05" pos="0 0 0.05" rgba="0.2 0.2 0.2 1"/>

    <body name="link1" pos="0 0 0.05">
      <joint name="shoulder" type="hinge" axis="0 0 1" damping="3.0"/>
      <geom name="link1" class="link" fromto="0 0 0 1.2 0 0" mass="1.0"/>
      <body name="link2" pos="1.2 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" damping="2.0" range="-2.6 2.6"/>
        <geom name="link2" class="link" fromto="0 0 0 0.7 0 0" mass="0.6"/>
        <body name="link3" pos="0.7 0 0">
          <!-- passive: no actuator below -->
          <joint name="wrist" type="hinge" axis="0 0 1" damping="0.3" stiffness="1.0"
                 range="-2.0 2.0"/>
          <geom name="link3" class="link" fromto="0 0 0 0.5 0 0" mass="0.3"
                rgba="0.5 0.7 0.95 1"/>
          <site name="tip" pos="0.5 0 0" size="0.03" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
    </body>

    <body name="box" pos="1.5 0.2 0.05">
      <joint name="box_x" type="slide" axis="1 0 0" frictionloss="2.5" damping="0.5"/>
      <joint name="box_y" type="slide" axis="0 1 0" frictionloss="2.5" damping="0.5"/>
      <joint name="box_yaw" type="hinge" axis="0 0 1" frictionloss="0.15" damping="0.02"/>
      <geom name="box" type="box" size="0.1 0.1 0.05" mass="0.5" contype="2" conaffinity="4"
            friction="0.5 0.005 0.0001" rgba="0.85 0.15 0.15 1"/>
    </body>

    <!-- Goal marker: drawn only (no contact, no mass). -->
    <site name="goal" type="box" size="0.1 0.1 0.002" pos="1.5 1.2 0.003"
          rgba="0.15 0.8 0.2 0.7"/>
  </worldbody>

  <actuator>
    <motor name="shoulder" joint="shoulder" gear="8" ctrlrange="-1 1"/>
    <motor name="elbow" joint="elbow" gear="6" ctrlrange="-1 1"/>
  </actuator>

  <keyframe>
    <!-- qpos = (shoulder, elbow, wrist, box_x, box_y, box_yaw): arm swung back, below the box -->
    <key name="start" qpos="-0.6 0 0 0 0 0"/>
  </keyframe>
</mujoco>
