<mujoco model="wrench_quad">
  <!--
    2 kg wrench-input benchmark quadrotor (seed 000, Zhang, Wu, Zheng, CTA 2023, Table 1; SPEC 2.3).
    One rigid body; the inertial is explicit and every geom is massless. The four actuators are
    the paper's virtual inputs (U1, U_phi, U_theta, U_psi): body-z thrust and three body torques,
    all on one site at the centre of mass. Arms and discs are decoration only.
    Sources of every number: README.md.
  -->
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast"/>

  <custom>
    <!-- seed 000 eq. 2: K1,2,3 = 0.010 N s/m; (K4 l, K5 l, K6) = (0.0024, 0.0024, 0.012) -->
    <numeric name="drag_linear" data="0.01 0.01 0.01"/>
    <numeric name="drag_quadratic" data="0 0 0"/>
    <numeric name="drag_angular" data="0.0024 0.0024 0.012"/>
  </custom>

  <default>
    <default class="wrench_quad">
      <geom mass="0"/>
      <site group="5" size="0.01" rgba="1 1 0 1"/>
      <!-- near-instantaneous channel: first-order lag 2 ms (README "Actuators") -->
      <general dyntype="filterexact" dynprm="0.002" gaintype="fixed" gainprm="1"
        biastype="affine" biasprm="0 0 0"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" mass="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" mass="0" density="0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="wq_frame" rgba="0.25 0.25 0.28 1"/>
    <material name="wq_body" rgba="0.8 0.8 0.82 1"/>
    <material name="wq_front" rgba="0.85 0.1 0.1 1"/>
    <!-- no rotors in this model: the discs are neutral grey -->
    <material name="wq_disc" rgba="0.6 0.6 0.65 0.45"/>
  </asset>

  <worldbody>
    <body name="wrench_quad" pos="0 0 0.06" childclass="wrench_quad">
      <freejoint name="root"/>
      <!-- seed 000 Table 1: m = 2.000 kg, Ix = Iy = 1.250, Iz = 2.500 kg m^2 -->
      <inertial pos="0 0 0" mass="2" diaginertia="1.25 1.25 2.5"/>
      <camera name="track" mode="trackcom" pos="-1.0 0 0.5" xyaxes="0 -1 0 0.5 0 1"/>

      <geom name="body" class="visual" type="box" size="0.06 0.06 0.025" material="wq_body"/>
      <geom name="front_marker" class="visual" type="box" size="0.02 0.008 0.008"
        pos="0.07 0 0.02" material="wq_front"/>
      <!-- arm length l = 0.2 m (seed 000 Table 1), drawn in plus configuration -->
      <geom name="arm_front" class="visual" type="capsule" size="0.008"
        fromto="0.05 0 0 0.2 0 0" material="wq_front"/>
      <geom name="arm_left" class="visual" type="capsule" size="0.008"
        fromto="0 0.05 0 0 0.2 0" material="wq_frame"/>
      <geom name="arm_back" class="visual" type="capsule" size="0.008"
        fromto="-0.05 0 0 -0.2 0 0" material="wq_frame"/>
      <geom name="arm_right" class="visual" type="capsule" size="0.008"
        fromto="0 -0.05 0 0 -0.2 0" material="wq_frame"/>
      <geom name="disc_front" class="visual" type="cylinder" size="0.09 0.002" pos="0.2 0 0.03"
        material="wq_disc"/>
      <geom name="disc_left" class="visual" type="cylinder" size="0.09 0.002" pos="0 0.2 0.03"
        material="wq_disc"/>
      <geom name="disc_back" class="visual" type="cylinder" size="0.09 0.002" pos="-0.2 0 0.03"
        material="wq_disc"/>
      <geom name="disc_right" class="visual" type="cylinder" size="0.09 0.002" pos="0 -0.2 0.03"
        material="wq_disc"/>
      <geom name="hub_front" class="visual" type="cylinder" size="0.015 0.015" pos="0.2 0 0.015"
        material="wq_frame"/>
      <geom name="hub_left" class="visual" type="cylinder" size="0.015 0.015" pos="0 0.2 0.015"
        material="wq_frame"/>
      <geom name="hub_back" class="visual" type="cylinder" size="0.015 0.015" pos="-0.2 0 0.015"
        material="wq_frame"/>
      <geom name="hub_right" class="visual" type="cylinder" size="0.015 0.015" pos="0 -0.2 0.015"
        material="wq_frame"/>

      <!-- collision: body box and the four arm ends -->
      <geom name="body_collision" class="collision" type="box" size="0.06 0.06 0.05"
        pos="0 0 -0.005"/>
      <geom name="front_collision" class="collision" type="sphere" size="0.02" pos="0.2 0 0.01"/>
      <geom name="left_collision" class="collision" type="sphere" size="0.02" pos="0 0.2 0.01"/>
      <geom name="back_collision" class="collision" type="sphere" size="0.02" pos="-0.2 0 0.01"/>
      <geom name="right_collision" class="collision" type="sphere" size="0.02" pos="0 -0.2 0.01"/>

      <!-- imu and the wrench site at the centre of mass, axes = body axes -->
      <site name="imu"/>
      <site name="thrust"/>
    </body>
  </worldbody>

  <actuator>
    <!-- ctrlranges: the paper gives no limits; wide on purpose (README "Actuators") -->
    <general name="thrust" class="wrench_quad" site="thrust" gear="0 0 1 0 0 0" ctrlrange="0 100"/>
    <general name="torque_x" class="wrench_quad" site="thrust" gear="0 0 0 1 0 0"
      ctrlrange="-100 100"/>
    <general name="torque_y" class="wrench_quad" site="thrust" gear="0 0 0 0 1 0"
      ctrlrange="-100 100"/>
    <general name="torque_z" class="wrench_quad" site="thrust" gear="0 0 0 0 0 1"
      ctrlrange="-100 100"/>
  </actuator>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
    <framequat name="body_quat" objtype="site" objname="imu"/>
    <framepos name="mocap_pos" objtype="site" objname="imu"/>
    <framelinvel name="mocap_vel" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <!-- thrust = m g = 2 * 9.81 N, torques 0 -->
    <key name="hover" qpos="0 0 1 1 0 0 0" ctrl="19.62 0 0 0" act="19.62 0 0 0"/>
  </keyframe>
</mujoco>
