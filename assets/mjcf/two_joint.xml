<!-- Two-joint arm of eq. (20) of the paper (adapted from Liu and Wang, 2011).
     Vertical x-z plane, q1 measured from the horizontal, hinge axes 0 -1 0 so that positive q raises
     the arm. Inertial parameters realise a = [2.9, 0.76, 0.87, 3.04, 0.87] exactly; see README.md. -->
<mujoco model="two_joint">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.8" integrator="Euler"/>

  <default>
    <joint type="hinge" axis="0 -1 0" damping="0" armature="0" frictionloss="0.02"/>
    <motor gear="1"/>
    <default class="visual">
      <geom type="capsule" contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>

  <asset>
    <material name="link1_mat" rgba="0.20 0.45 0.80 1"/>
    <material name="link2_mat" rgba="0.85 0.45 0.15 1"/>
    <material name="base_mat" rgba="0.3 0.3 0.3 1"/>
  </asset>

  <worldbody>
    <light name="top_light" pos="0 -3 3" dir="0 1 -1"/>
    <geom name="base_geom" class="visual" type="cylinder" size="0.06 0.05" euler="1.5708 0 0" material="base_mat"/>
    <body name="link1" pos="0 0 0">
      <joint name="joint1"/>
      <inertial pos="0.5 0 0" mass="4.08" diaginertia="0.01 0.88 0.88"/>
      <geom name="link1_geom" class="visual" fromto="0 0 0 1 0 0" size="0.04" material="link1_mat"/>
      <body name="link2" pos="1 0 0">
        <joint name="joint2"/>
        <inertial pos="0.87 0 0" mass="1" diaginertia="0.0001 0.0031 0.0031"/>
        <geom name="link2_geom" class="visual" fromto="0 0 0 1 0 0" size="0.03" material="link2_mat"/>
        <site name="tip" pos="1 0 0" size="0.02"/>
      </body>
    </body>
  </worldbody>

  <!-- Torque limits (N m): 1.5 x the largest |tau| of the data presets and tracking runs, rounded up
       to 10 N m (README.md, scripts/torque_envelope.py). -->
  <actuator>
    <motor name="motor1" joint="joint1" ctrlrange="-510 510"/>
    <motor name="motor2" joint="joint2" ctrlrange="-710 710"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0.09 -0.09" qvel="0 0"/>
  </keyframe>
</mujoco>
