<!-- Universal Robots UR5e, 6 joints, torque-controlled.
     Kinematics, joint limits, inertial figures and armature from MuJoCo Menagerie's
     universal_robots_ur5e/ur5e.xml (BSD-3-Clause, see ur5e/LICENSE and ur5e/README.md);
     primitive geoms instead of meshes, motors with Universal Robots' published torque limits instead
     of position servos. Derivation of every parameter: ur5e/README.md. -->
<mujoco model="ur5e">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler">
    <!-- The benchmark's dynamics have no contact term: collision geoms are for checks only. -->
    <flag contact="disable"/>
  </option>

  <default>
    <default class="ur5e">
      <joint type="hinge" axis="0 1 0" range="-6.28319 6.28319" armature="0.1" damping="0" frictionloss="0.02"/>
      <site size="0.01" group="4"/>
      <default class="size3">
        <motor gear="1" ctrlrange="-150 150"/>
        <default class="size3_limited">
          <joint range="-3.1415 3.1415"/>
        </default>
      </default>
      <default class="size1">
        <motor gear="1" ctrlrange="-28 28"/>
      </default>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" density="0" material="linkgray"/>
      </default>
      <default class="collision">
        <geom type="capsule" contype="1" conaffinity="1" group="3" density="0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="black" rgba="0.033 0.033 0.033 1"/>
    <material name="jointgray" rgba="0.278 0.278 0.278 1"/>
    <material name="linkgray" rgba="0.82 0.82 0.82 1"/>
    <material name="urblue" rgba="0.49 0.678 0.8 1"/>
  </asset>

  <worldbody>
    <light name="top_light" pos="0 -1 2.5" dir="0 0.4 -1"/>
    <body name="base" quat="1 0 0 1" childclass="ur5e">
      <inertial mass="4.0" pos="0 0 0" diaginertia="0.00443333156 0.00443333156 0.0072"/>
      <geom name="base_visual" class="visual" type="cylinder" fromto="0 0 0 0 0 0.09" size="0.075" material="black"/>
      <geom name="base_collision" class="collision" type="cylinder" fromto="0 0 0 0 0 0.09" size="0.075"/>
      <body name="shoulder_link" pos="0 0 0.163">
        <inertial mass="3.7" pos="0 0 0" diaginertia="0.0102675 0.0102675 0.00666"/>
        <joint name="shoulder_pan_joint" class="size3" axis="0 0 1"/>
        <geom name="shoulder_visual" class="visual" type="cylinder" fromto="0 0 -0.1 0 0 0.02" size="0.06" material="urblue"/>
        <geom name="shoulder_collision" class="collision" fromto="0 0 -0.1 0 0 0.02" size="0.06"/>
        <body name="upper_arm_link" pos="0 0.138 0" quat="1 0 1 0">
          <inertial mass="8.393" pos="0 0 0.2125" diaginertia="0.133886 0.133886 0.0151074"/>
          <joint name="shoulder_lift_joint" class="size3"/>
          <geom name="upper_arm_joint_visual" class="visual" type="cylinder" fromto="0 -0.07 0 0 0.05 0" size="0.06" material="jointgray"/>
          <geom name="upper_arm_visual" class="visual" fromto="0 0 0 0 0 0.425" size="0.05"/>
          <geom name="upper_arm_collision" class="collision" fromto="0 0 0.06 0 0 0.37" size="0.05"/>
          <body name="forearm_link" pos="0 -0.131 0.425">
            <inertial mass="2.275" pos="0 0 0.196" diaginertia="0.0311796 0.0311796 0.004095"/>
            <joint name="elbow_joint" class="size3_limited"/>
            <geom name="forearm_joint_visual" class="visual" type="cylinder" fromto="0 0 0 0 0.14 0" size="0.055" material="jointgray"/>
            <geom name="forearm_visual" class="visual" fromto="0 0 0 0 0 0.392" size="0.038"/>
            <geom name="forearm_collision" class="collision" fromto="0 0 0.06 0 0 0.34" size="0.038"/>
            <body name="wrist_1_link" pos="0 0 0.392" quat="1 0 1 0">
              <inertial mass="1.219" pos="0 0.127 0" diaginertia="0.0025599 0.0025599 0.0021942"/>
              <joint name="wrist_1_joint" class="size1"/>
              <geom name="wrist_1_visual" class="visual" fromto="0 0 0 0 0.127 0" size="0.04" material="urblue"/>
              <geom name="wrist_1_collision" class="collision" fromto="0 0.03 0 0 0.1 0" size="0.04"/>
              <body name="wrist_2_link" pos="0 0.127 0">
                <inertial mass="1.219" pos="0 0 0.1" diaginertia="0.0025599 0.0025599 0.0021942"/>
                <joint name="wrist_2_joint" class="size1" axis="0 0 1"/>
                <geom name="wrist_2_visual" class="visual" fromto="0 0 0 0 0 0.1" size="0.04" material="urblue"/>
                <geom name="wrist_2_collision" class="collision" fromto="0 0 0.03 0 0 0.07" size="0.04"/>
                <body name="wrist_3_link" pos="0 0 0.1">
                  <inertial mass="0.1889" pos="0 0.0771683 0" quat="1 0 0 1"
                    diaginertia="0.000132134 9.90863e-05 9.90863e-05"/>
                  <joint name="wrist_3_joint" class="size1"/>
                  <geom name="wrist_3_visual" class="visual" type="cylinder" fromto="0 0.06 0 0 0.1 0" size="0.04" material="black"/>
                  <geom name="wrist_3_collision" class="collision" type="cylinder" fromto="0 0.06 0 0 0.1 0" size="0.04"/>
                  <site name="tip" pos="0 0.1 0" quat="-1 1 0 0"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor class="size3" name="shoulder_pan" joint="shoulder_pan_joint"/>
    <motor class="size3" name="shoulder_lift" joint="shoulder_lift_joint"/>
    <motor class="size3" name="elbow" joint="elbow_joint"/>
    <motor class="size1" name="wrist_1" joint="wrist_1_joint"/>
    <motor class="size1" name="wrist_2" joint="wrist_2_joint"/>
    <motor class="size1" name="wrist_3" joint="wrist_3_joint"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="-1.5708 -1.5708 1.5708 -1.5708 -1.5708 0" qvel="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
