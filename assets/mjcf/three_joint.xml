<!-- Three-joint yaw-pitch-pitch arm (after Truong et al., 2019). Base yaw about the vertical, then
     shoulder and elbow pitch; q2 and q3 measured from the vertical. Parameters are this project's
     decision (DESIGN §2); see README.md. -->
<mujoco model="three_joint">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler"/>

  <default>
    <joint type="hinge" damping="0" armature="0" frictionloss="0.02"/>
    <motor gear="1"/>
    <default class="visual">
      <geom type="capsule" contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>

  <asset>
    <material name="base_mat" rgba="0.3 0.3 0.3 1"/>
    <material name="upper_mat" rgba="0.20 0.45 0.80 1"/>
    <material name="fore_mat" rgba="0.85 0.45 0.15 1"/>
  </asset>

  <worldbody>
    <light name="top_light" pos="0 -3 3" dir="0 1 -1"/>
    <geom name="pedestal_geom" class="visual" type="cylinder" fromto="0 0 -0.3 0 0 -0.05" size="0.08" material="base_mat"/>
    <body name="base" pos="0 0 0">
      <joint name="joint1" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.30 0.30 0.30"/>
      <geom name="base_geom" class="visual" type="cylinder" fromto="0 0 -0.05 0 0 0.0" size="0.07" material="base_mat"/>
      <body name="upper_arm" pos="0 0 0">
        <joint name="joint2" axis="0 1 0"/>
        <!-- slender rod: transverse m l^2/12 = 0.24043, axial m r^2/2 with r = 0.02 m -->
        <inertial pos="0 0 0.216" mass="15.46" diaginertia="0.24043392 0.24043392 0.003092"/>
        <geom name="upper_arm_geom" class="visual" fromto="0 0 0 0 0 0.432" size="0.035" material="upper_mat"/>
        <body name="forearm" pos="0 0 0.432">
          <joint name="joint3" axis="0 1 0"/>
          <inertial pos="0 0 0.164" mass="9.55" diaginertia="0.14989998 0.14989998 0.00191"/>
          <geom name="forearm_geom" class="visual" fromto="0 0 0 0 0 0.434" size="0.028" material="fore_mat"/>
          <site name="tip" pos="0 0 0.434" size="0.02"/>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Torque limits (N m): 1.5 x the largest |tau| of the data presets and tracking runs, rounded up
       to 10 N m (README.md, scripts/torque_envelope.py). -->
  <actuator>
    <motor name="motor1" joint="joint1" ctrlrange="-30 30"/>
    <motor name="motor2" joint="joint2" ctrlrange="-2420 2420"/>
    <motor name="motor3" joint="joint3" ctrlrange="-580 580"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0.0001 0.01 0.05" qvel="0 0 0"/>
  </keyframe>
</mujoco>
