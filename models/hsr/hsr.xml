<!--
HSR-like mobile manipulator (one robot). This file is the single kinematic source:
MuJoCo compiles it (the scene attaches two copies with prefixes) and Pinocchio builds
its model from it with pinocchio.buildModelFromMJCF. Dimensions follow the Toyota HSR
(hsrb_description): arm_lift origin 0.340 m above the base, arm_flex origin at
(0.141, 0.078, 0) from the lift link, upper arm 0.345 m, palm 0.14 m past the wrist.

Frames: x forward, y left, z up. The planar base is a chain base_x (slide) ->
base_y (slide) -> base_yaw (hinge), so every body carries at most one joint, which
both MuJoCo and Pinocchio's MJCF parser read the same way.
At arm_flex = -pi/2 the upper arm points forward; with arm_flex + wrist_flex = -pi the
hand points straight down. The fingers slide along the hand's y axis.

Actuators: base and arm joints use integrated-velocity servos (ctrl is a velocity,
the activation is the integrated position setpoint, as on the real robot's velocity
interface); the gripper is one motor on a fixed tendon over the two fingers, which an equality
constraint links to move symmetrically like a parallel gripper's mechanism, so a positive
control squeezes both fingers with equal force and the grip resists sideways loads. The finger slides carry 0.2 kg of
armature (the reflected inertia of the hand motor's gearing): a 60 g finger alone makes its soft joint
limit yield by centimetres when the hand is pressed onto an object's edge (seen: the pads spread to
0.081 m around the 0.16 m wide board and held it), with it the limit holds. Ranges: base 0.22 m/s, 1.0 rad/s yaw, arm_lift 0.2 m/s,
arm_flex 1.2 rad/s, wrist_flex 1.5 rad/s, gripper 14.3 N per finger (the HSR hand: 1 N m of grasp effort over a 0.07 m moment arm, as hsrb_interface converts it). The servos' setpoints
(activations) may run 0.1 m / 0.2 rad past the joint limits, like a naive velocity
interface: without the safety filter a command that keeps pushing drives the joint into
its hard stop (a measurable limit violation); the safety filter is what keeps it inside.
-->
<mujoco model="hsr_like">
  <compiler angle="radian" autolimits="true"/>

  <worldbody>
    <body name="base_x_link">
      <joint name="base_x" type="slide" axis="1 0 0" damping="50"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="0.01 0.01 0.01"/>
      <body name="base_y_link">
        <joint name="base_y" type="slide" axis="0 1 0" damping="50"/>
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.01 0.01 0.01"/>
        <body name="base_link">
          <joint name="base_yaw" type="hinge" axis="0 0 1" damping="20"/>
          <inertial pos="0 0 0.15" mass="35" diaginertia="0.9 0.9 0.8"/>
          <geom name="base_body" type="cylinder" size="0.215 0.12" pos="0 0 0.14"
                contype="2" conaffinity="1" rgba="0.85 0.85 0.85 1"/>
          <geom name="base_mast" type="box" size="0.06 0.06 0.25" pos="-0.05 0 0.51"
                contype="2" conaffinity="1" rgba="0.2 0.2 0.2 1"/>
          <site name="base_site" pos="0 0 0" size="0.01"/>
          <body name="arm_lift_link" pos="0 0 0.340">
            <joint name="arm_lift_joint" type="slide" axis="0 0 1" range="0 0.69" damping="100"/>
            <inertial pos="0.07 0.04 0" mass="1.5" diaginertia="0.01 0.01 0.01"/>
            <geom name="arm_lift_carriage" type="box" size="0.06 0.07 0.05" pos="0.07 0.02 0"
                  contype="2" conaffinity="1" rgba="0.9 0.9 0.9 1"/>
            <body name="arm_flex_link" pos="0.141 0.078 0" gravcomp="1">
              <joint name="arm_flex_joint" type="hinge" axis="0 -1 0" range="-2.62 0" damping="10"/>
              <inertial pos="0 0 0.17" mass="1.2" diaginertia="0.013 0.013 0.002"/>
              <geom name="upper_arm" type="capsule" fromto="0 0 0 0 0 0.345" size="0.04"
                    contype="2" conaffinity="1" rgba="0.9 0.9 0.9 1"/>
              <body name="wrist_flex_link" pos="0 0 0.345" gravcomp="1">
                <joint name="wrist_flex_joint" type="hinge" axis="0 -1 0" range="-1.92 1.22" damping="3"/>
                <inertial pos="0 0 0.09" mass="0.6" diaginertia="0.002 0.002 0.001"/>
                <geom name="wrist" type="cylinder" fromto="0 0 0.0 0 0 0.10" size="0.035"
                      contype="2" conaffinity="1" rgba="0.3 0.3 0.3 1"/>
                <geom name="palm" type="box" size="0.025 0.075 0.02" pos="0 0 0.12"
                      contype="2" conaffinity="1" rgba="0.3 0.3 0.3 1"/>
                <site name="ee_site" pos="0 0 0.19" size="0.008" rgba="1 0 0 1"/>
                <body name="hand_l_finger_link" pos="0 0 0.14" gravcomp="1">
                  <joint name="hand_l_finger_joint" type="slide" axis="0 1 0" range="0 0.065" damping="5" armature="0.2" solreflimit="0.005 1"/>
                  <inertial pos="0 0.01 0.04" mass="0.05" diaginertia="2e-5 2e-5 1e-5"/>
                  <geom name="hand_l_finger" type="box" size="0.012 0.004 0.035" pos="0 0.016 0.035"
                        contype="2" conaffinity="1" rgba="0.3 0.3 0.3 1"/>
                  <body name="hand_l_pad_link" pos="0 0.008 0.05">
                    <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
                    <geom name="hand_l_pad" type="box" size="0.015 0.006 0.025"
                          friction="1.0 0.005 0.0001" contype="2" conaffinity="1" rgba="0.1 0.6 0.9 1"/>
                    <site name="hand_l_fingertip_site" pos="0 0 0" size="0.005"/>
                  </body>
                </body>
                <body name="hand_r_finger_link" pos="0 0 0.14" gravcomp="1">
                  <joint name="hand_r_finger_joint" type="slide" axis="0 -1 0" range="0 0.065" damping="5" armature="0.2" solreflimit="0.005 1"/>
                  <inertial pos="0 -0.01 0.04" mass="0.05" diaginertia="2e-5 2e-5 1e-5"/>
                  <geom name="hand_r_finger" type="box" size="0.012 0.004 0.035" pos="0 -0.016 0.035"
                        contype="2" conaffinity="1" rgba="0.3 0.3 0.3 1"/>
                  <body name="hand_r_pad_link" pos="0 -0.008 0.05">
                    <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
                    <geom name="hand_r_pad" type="box" size="0.015 0.006 0.025"
                          friction="1.0 0.005 0.0001" contype="2" conaffinity="1" rgba="0.1 0.6 0.9 1"/>
                    <site name="hand_r_fingertip_site" pos="0 0 0" size="0.005"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <fixed name="gripper_tendon">
      <joint joint="hand_l_finger_joint" coef="1"/>
      <joint joint="hand_r_finger_joint" coef="1"/>
    </fixed>
  </tendon>

  <equality>
    <!-- The two fingers are mechanically linked (a parallel gripper): they move symmetrically. -->
    <joint name="finger_mirror" joint1="hand_l_finger_joint" joint2="hand_r_finger_joint" polycoef="0 1 0 0 0"
           solref="0.005 1"/>
  </equality>

  <actuator>
    <intvelocity name="base_x_vel" joint="base_x" kp="4000" kv="600" ctrlrange="-0.22 0.22" actrange="-50 50"/>
    <intvelocity name="base_y_vel" joint="base_y" kp="4000" kv="600" ctrlrange="-0.22 0.22" actrange="-50 50"/>
    <intvelocity name="base_yaw_vel" joint="base_yaw" kp="800" kv="100" ctrlrange="-1.0 1.0" actrange="-100 100"/>
    <intvelocity name="arm_lift_vel" joint="arm_lift_joint" kp="20000" kv="1000" ctrlrange="-0.2 0.2" actrange="-0.1 0.79" forcerange="-1000 1000"/>
    <intvelocity name="arm_flex_vel" joint="arm_flex_joint" kp="800" kv="40" ctrlrange="-1.2 1.2" actrange="-2.82 0.2" forcerange="-150 150"/>
    <intvelocity name="wrist_flex_vel" joint="wrist_flex_joint" kp="400" kv="12" ctrlrange="-1.5 1.5" actrange="-2.12 1.42" forcerange="-40 40"/>
    <motor name="gripper_motor" tendon="gripper_tendon" gear="-14.2857" ctrlrange="-1 1"/>
  </actuator>

  <sensor>
    <force name="hand_l_fingertip_force" site="hand_l_fingertip_site"/>
    <force name="hand_r_fingertip_force" site="hand_r_fingertip_site"/>
    <!-- End-effector pose in the world frame: the motion-capture reading of the paper's setup. -->
    <framepos name="ee_pos" objtype="site" objname="ee_site"/>
    <framequat name="ee_quat" objtype="site" objname="ee_site"/>
  </sensor>
</mujoco>
