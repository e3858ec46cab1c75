<mujoco model="pixhawk_quad">
  <!--
    0.625 kg Pixhawk quadrotor, plus configuration (seed 002, Liao, Zong, Ma, CTA 2015; SPEC 2.1).
    One rigid body; the inertial is explicit and every geom is massless. Rotor sites: z axis =
    thrust direction. Actuator ctrl = commanded rotor thrust in N. Sources of every number: README.md.
  -->
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast"/>

  <custom>
    <!-- Aerodynamic drag in body axes, applied by uav_mj (not by MuJoCo); see README "Drag". -->
    <numeric name="drag_linear" data="0 0 0"/>
    <numeric name="drag_quadratic" data="0.00735 0.00735 0.01225"/>
    <numeric name="drag_angular" data="0.0002 0.0002 0.0002"/>
  </custom>

  <default>
    <default class="pixhawk_quad">
      <geom mass="0"/>
      <site group="5" size="0.005" rgba="1 1 0 1"/>
      <!-- first-order motor lag tau = 0.03 s, thrust 0..5 N (seed 002 Table 1) -->
      <general dyntype="filterexact" dynprm="0.03" gaintype="fixed" gainprm="1"
        biastype="affine" biasprm="0 0 0" ctrlrange="0 5"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" mass="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" mass="0" density="0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="pq_carbon" rgba="0.12 0.12 0.13 1"/>
    <material name="pq_front" rgba="0.85 0.1 0.1 1"/>
    <material name="pq_board" rgba="0.15 0.3 0.75 1"/>
    <material name="pq_battery" rgba="0.85 0.75 0.15 1"/>
    <material name="pq_motor" rgba="0.55 0.55 0.6 1"/>
    <!-- rotor discs: clockwise (seen from above) orange-red, counter-clockwise blue-green -->
    <material name="pq_cw" rgba="0.95 0.35 0.1 0.55"/>
    <material name="pq_ccw" rgba="0.1 0.65 0.65 0.55"/>
  </asset>

  <worldbody>
    <body name="pixhawk_quad" pos="0 0 0.05" childclass="pixhawk_quad">
      <freejoint name="root"/>
      <!-- seed 002 Sec. 3.1: m = 0.625 kg, Ixx, Iyy, Izz = 2.3e-3, 2.4e-3, 2.6e-3 kg m^2 -->
      <inertial pos="0 0 0" mass="0.625" diaginertia="0.0023 0.0024 0.0026"/>
      <camera name="track" mode="trackcom" pos="-0.7 0 0.35" xyaxes="0 -1 0 0.5 0 1"/>

      <!-- stacked 2 mm carbon plates (seed 002 Fig. 1), flight controller, battery -->
      <geom name="plate_top" class="visual" type="box" size="0.045 0.045 0.001" pos="0 0 0.022"
        material="pq_carbon"/>
      <geom name="plate_mid" class="visual" type="box" size="0.05 0.05 0.001" pos="0 0 0"
        material="pq_carbon"/>
      <geom name="plate_bottom" class="visual" type="box" size="0.045 0.045 0.001"
        pos="0 0 -0.02" material="pq_carbon"/>
      <geom name="pixhawk" class="visual" type="box" size="0.04 0.025 0.008" pos="0 0 0.009"
        material="pq_board"/>
      <geom name="battery" class="visual" type="box" size="0.052 0.017 0.012" pos="0 0 -0.033"
        material="pq_battery"/>
      <!-- arms (255 mm motor to motor); the front (+x) arm is red -->
      <geom name="arm1" class="visual" type="capsule" size="0.006" fromto="0.03 0 0 0.1275 0 0"
        material="pq_front"/>
      <geom name="arm2" class="visual" type="capsule" size="0.006" fromto="0 0.03 0 0 0.1275 0"
        material="pq_carbon"/>
      <geom name="arm3" class="visual" type="capsule" size="0.006" fromto="-0.03 0 0 -0.1275 0 0"
        material="pq_carbon"/>
      <geom name="arm4" class="visual" type="capsule" size="0.006" fromto="0 -0.03 0 0 -0.1275 0"
        material="pq_carbon"/>
      <geom name="front_marker" class="visual" type="box" size="0.012 0.004 0.004"
        pos="0.062 0 0.012" material="pq_front"/>
      <!-- motors (rated 20000 r/min, 5 N max lift) -->
      <geom name="motor1" class="visual" type="cylinder" size="0.014 0.011" pos="0.1275 0 0.013"
        material="pq_motor"/>
      <geom name="motor2" class="visual" type="cylinder" size="0.014 0.011" pos="0 0.1275 0.013"
        material="pq_motor"/>
      <geom name="motor3" class="visual" type="cylinder" size="0.014 0.011" pos="-0.1275 0 0.013"
        material="pq_motor"/>
      <geom name="motor4" class="visual" type="cylinder" size="0.014 0.011" pos="0 -0.1275 0.013"
        material="pq_motor"/>
      <!-- 6-inch (152.4 mm) propeller discs at the hubs -->
      <geom name="prop1" class="visual" type="cylinder" size="0.0762 0.0015" pos="0.1275 0 0.027"
        material="pq_cw"/>
      <geom name="prop2" class="visual" type="cylinder" size="0.0762 0.0015" pos="0 0.1275 0.027"
        material="pq_ccw"/>
      <geom name="prop3" class="visual" type="cylinder" size="0.0762 0.0015"
        pos="-0.1275 0 0.027" material="pq_cw"/>
      <geom name="prop4" class="visual" type="cylinder" size="0.0762 0.0015"
        pos="0 -0.1275 0.027" material="pq_ccw"/>

      <!-- collision: frame stack with battery, and the four motors -->
      <geom name="frame_collision" class="collision" type="box" size="0.052 0.052 0.0225"
        pos="0 0 -0.0225"/>
      <geom name="motor1_collision" class="collision" type="sphere" size="0.016"
        pos="0.1275 0 0.013"/>
      <geom name="motor2_collision" class="collision" type="sphere" size="0.016"
        pos="0 0.1275 0.013"/>
      <geom name="motor3_collision" class="collision" type="sphere" size="0.016"
        pos="-0.1275 0 0.013"/>
      <geom name="motor4_collision" class="collision" type="sphere" size="0.016"
        pos="0 -0.1275 0.013"/>

      <!-- imu at the centre of mass, axes = body axes -->
      <site name="imu"/>
      <!-- rotor hubs; plus configuration, L = 0.1275 m (seed 002 eq. 8): 1 front, 2 left -->
      <site name="rotor1" pos="0.1275 0 0.027"/>
      <site name="rotor2" pos="0 0.1275 0.027"/>
      <site name="rotor3" pos="-0.1275 0 0.027"/>
      <site name="rotor4" pos="0 -0.1275 0.027"/>
    </body>
  </worldbody>

  <actuator>
    <!-- gear[5] = +-kM/kF = +-2.091e-8/2.103e-6 m; + for clockwise rotors 1, 3 (seed 002 Sec. 2.2) -->
    <general name="rotor1" class="pixhawk_quad" site="rotor1" gear="0 0 1 0 0 0.0099429386590584885"/>
    <general name="rotor2" class="pixhawk_quad" site="rotor2" gear="0 0 1 0 0 -0.0099429386590584885"/>
    <general name="rotor3" class="pixhawk_quad" site="rotor3" gear="0 0 1 0 0 0.0099429386590584885"/>
    <general name="rotor4" class="pixhawk_quad" site="rotor4" gear="0 0 1 0 0 -0.0099429386590584885"/>
  </actuator>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
    <framequat name="body_quat" objtype="site" objname="imu"/>
    <framepos name="mocap_pos" objtype="site" objname="imu"/>
    <framelinvel name="mocap_vel" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <!-- thrust per rotor = m g / 4 = 0.625 * 9.81 / 4 N -->
    <key name="hover" qpos="0 0 1 1 0 0 0"
      ctrl="1.5328125000000001 1.5328125000000001 1.5328125000000001 1.5328125000000001"
      act="1.5328125000000001 1.5328125000000001 1.5328125000000001 1.5328125000000001"/>
  </keyframe>
</mujoco>
