<!-- KUKA LBR iiwa 14 R820, 7 joints, torque-controlled.
     Kinematics, joint limits and inertial figures from MuJoCo Menagerie's kuka_iiwa_14/iiwa14.xml
     (BSD-3-Clause, from Drake's URDF; see iiwa14/LICENSE and iiwa14/README.md); primitive geoms
     instead of meshes, motors with KUKA's published torque limits instead of position servos.
     Derivation of every parameter: iiwa14/README.md. -->
<mujoco model="iiwa14">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler">
    <!-- The benchmark's dynamics have no contact term: collision geoms are for checks only. -->
    <flag contact="disable"/>
  </option>

  <default>
    <default class="iiwa">
      <joint type="hinge" axis="0 0 1" armature="0.1" damping="0" frictionloss="0.02"/>
      <motor gear="1"/>
      <site size="0.01" group="4"/>
      <!-- joint classes as in Menagerie: A1, A3, A5 range +-170 deg; A2, A4, A6 +-120 deg; A7 +-175 deg -->
      <default class="joint1">
        <joint range="-2.96706 2.96706"/>
      </default>
      <default class="joint2">
        <joint range="-2.0944 2.0944"/>
      </default>
      <default class="joint3">
        <joint range="-3.05433 3.05433"/>
      </default>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" density="0" material="gray"/>
      </default>
      <default class="collision">
        <geom type="capsule" contype="1" conaffinity="1" group="3" density="0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="gray" rgba="0.4 0.4 0.4 1"/>
    <material name="light_gray" rgba="0.6 0.6 0.6 1"/>
    <material name="orange" rgba="1 0.423529 0.0392157 1"/>
  </asset>

  <worldbody>
    <light name="top_light" pos="0 0 2.5" dir="0 0 -1"/>
    <body name="base" childclass="iiwa">
      <inertial mass="5" pos="-0.1 0 0.07" diaginertia="0.05 0.06 0.03"/>
      <geom name="base_visual" class="visual" type="cylinder" fromto="0 0 0 0 0 0.15" size="0.11" material="light_gray"/>
      <geom name="base_collision" class="collision" type="cylinder" fromto="0 0 0 0 0 0.15" size="0.11"/>
      <body name="link1" pos="0 0 0.1575">
        <inertial mass="5.76" pos="0 -0.03 0.12" diaginertia="0.0333 0.033 0.0123"/>
        <joint name="joint1" class="joint1"/>
        <geom name="link1_visual" class="visual" fromto="0 0 0 0 -0.03 0.2025" size="0.075"/>
        <geom name="link1_collision" class="collision" fromto="0 0 0.02 0 -0.03 0.16" size="0.075"/>
        <body name="link2" pos="0 0 0.2025" quat="0 0 1 1">
          <inertial mass="6.35" pos="0.0003 0.059 0.042" diaginertia="0.0305 0.0304 0.011"/>
          <joint name="joint2" class="joint2"/>
          <geom name="link2_visual" class="visual" fromto="0 0 0.04 0 0.2045 0" size="0.075" material="orange"/>
          <geom name="link2_collision" class="collision" fromto="0 0.04 0.03 0 0.17 0" size="0.075"/>
          <body name="link3" pos="0 0.2045 0" quat="0 0 1 1">
            <inertial mass="3.5" pos="0 0.03 0.13" diaginertia="0.025 0.0238 0.0076"/>
            <joint name="joint3" class="joint1"/>
            <geom name="link3_visual" class="visual" fromto="0 0 0 0 0.04 0.2155" size="0.065"/>
            <geom name="link3_collision" class="collision" fromto="0 0.01 0.04 0 0.04 0.18" size="0.065"/>
            <body name="link4" pos="0 0 0.2155" quat="1 1 0 0">
              <inertial mass="3.5" pos="0 0.067 0.034" diaginertia="0.017 0.0164 0.006"/>
              <joint name="joint4" class="joint2"/>
              <geom name="link4_visual" class="visual" fromto="0 0 0.04 0 0.1845 0" size="0.065" material="orange"/>
              <geom name="link4_collision" class="collision" fromto="0 0.04 0.03 0 0.15 0" size="0.065"/>
              <body name="link5" pos="0 0.1845 0" quat="0 0 1 1">
                <inertial mass="3.5" pos="0.0001 0.021 0.076" diaginertia="0.01 0.0087 0.00449"/>
                <joint name="joint5" class="joint1"/>
                <geom name="link5_visual" class="visual" fromto="0 0 0 0 0.06 0.2155" size="0.055"/>
                <geom name="link5_collision" class="collision" fromto="0 0.01 0.04 0 0.06 0.17" size="0.055"/>
                <body name="link6" pos="0 0 0.2155" quat="1 1 0 0">
                  <inertial mass="1.8" pos="0 0.0006 0.0004" diaginertia="0.0049 0.0047 0.0036"/>
                  <joint name="joint6" class="joint2"/>
                  <geom name="link6_visual" class="visual" fromto="0 -0.03 0 0 0.081 0" size="0.06" material="orange"/>
                  <geom name="link6_collision" class="collision" fromto="0 -0.03 0 0 0.04 0" size="0.06"/>
                  <body name="link7" pos="0 0.081 0" quat="0 0 1 1">
                    <inertial mass="1.2" pos="0 0 0.02" diaginertia="0.001 0.001 0.001"/>
                    <joint name="joint7" class="joint3"/>
                    <geom name="link7_visual" class="visual" type="cylinder" fromto="0 0 0 0 0 0.045" size="0.05" material="light_gray"/>
                    <geom name="link7_collision" class="collision" type="cylinder" fromto="0 0 0 0 0 0.045" size="0.05"/>
                    <site name="tip" pos="0 0 0.045"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- KUKA LBR iiwa 14 R820 maximum joint torques (N m), A1..A7: 320 320 176 176 110 40 40. -->
  <actuator>
    <motor class="iiwa" name="motor1" joint="joint1" ctrlrange="-320 320"/>
    <motor class="iiwa" name="motor2" joint="joint2" ctrlrange="-320 320"/>
    <motor class="iiwa" name="motor3" joint="joint3" ctrlrange="-176 176"/>
    <motor class="iiwa" name="motor4" joint="joint4" ctrlrange="-176 176"/>
    <motor class="iiwa" name="motor5" joint="joint5" ctrlrange="-110 110"/>
    <motor class="iiwa" name="motor6" joint="joint6" ctrlrange="-40 40"/>
    <motor class="iiwa" name="motor7" joint="joint7" ctrlrange="-40 40"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0.785398 0 -1.5708 0 0 0" qvel="0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
