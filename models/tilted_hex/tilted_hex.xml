<mujoco model="tilted_hex">
  <!--
    7.5 kg hex-rotor with every rotor axis tilted 10 deg about its own arm, alternating
    (seed 001, Wang, Zhao, Bai et al., J. Zhejiang Univ. 2018; SPEC 2.2). One rigid body; the
    inertial is explicit and every geom is massless. Rotor sites: z axis = (tilted) thrust
    direction. Actuator ctrl = commanded rotor thrust in N. Sources of every number: README.md.
  -->
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast"/>

  <custom>
    <!-- Aerodynamic drag in body axes, applied by uav_mj (not by MuJoCo); see README "Drag". -->
    <numeric name="drag_linear" data="0 0 0"/>
    <numeric name="drag_quadratic" data="0.03675 0.03675 0.0735"/>
    <numeric name="drag_angular" data="0.01 0.01 0.01"/>
  </custom>

  <default>
    <default class="tilted_hex">
      <geom mass="0"/>
      <site group="5" size="0.01" rgba="1 1 0 1"/>
      <!-- first-order motor lag tau = 0.06 s, thrust 0..25 N (README "Actuators") -->
      <general dyntype="filterexact" dynprm="0.06" gaintype="fixed" gainprm="1"
        biastype="affine" biasprm="0 0 0" ctrlrange="0 25"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" mass="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" mass="0" density="0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="th_carbon" rgba="0.12 0.12 0.13 1"/>
    <material name="th_front" rgba="0.85 0.1 0.1 1"/>
    <material name="th_shell" rgba="0.75 0.75 0.78 1"/>
    <material name="th_battery" rgba="0.85 0.75 0.15 1"/>
    <material name="th_motor" rgba="0.55 0.55 0.6 1"/>
    <!-- rotor discs: clockwise (seen from above) orange-red, counter-clockwise blue-green -->
    <material name="th_cw" rgba="0.95 0.35 0.1 0.5"/>
    <material name="th_ccw" rgba="0.1 0.65 0.65 0.5"/>
  </asset>

  <worldbody>
    <body name="tilted_hex" pos="0 0 0.33" childclass="tilted_hex">
      <freejoint name="root"/>
      <!-- seed 001 Table 1: max take-off mass 7.5 kg, Ix = Iy = 0.363, Iz = 0.651 kg m^2 -->
      <inertial pos="0 0 0" mass="7.5" diaginertia="0.363 0.363 0.651"/>
      <camera name="track" mode="trackcom" pos="-2.2 0 1.1" xyaxes="0 -1 0 0.5 0 1"/>

      <!-- hub, cover, battery -->
      <geom name="hub" class="visual" type="cylinder" size="0.13 0.012" pos="0 0 -0.035"
        material="th_carbon"/>
      <geom name="cover" class="visual" type="ellipsoid" size="0.11 0.09 0.045"
        pos="0 0 -0.005" material="th_shell"/>
      <geom name="battery" class="visual" type="box" size="0.12 0.06 0.035" pos="0 0 -0.085"
        material="th_battery"/>
      <geom name="front_marker" class="visual" type="capsule" size="0.012"
        fromto="0.1 0 0.01 0.2 0 0.01" material="th_front"/>
      <!-- six carbon arms in one plane, 60 deg apart; hub to rotor axis 0.45 m -->
      <geom name="arm1" class="visual" type="capsule" size="0.012"
        fromto="0.0952628 -0.055 -0.035 0.389711 -0.225 -0.035" material="th_carbon"/>
      <geom name="arm2" class="visual" type="capsule" size="0.012"
        fromto="0 -0.11 -0.035 0 -0.45 -0.035" material="th_carbon"/>
      <geom name="arm3" class="visual" type="capsule" size="0.012"
        fromto="-0.0952628 -0.055 -0.035 -0.389711 -0.225 -0.035" material="th_carbon"/>
      <geom name="arm4" class="visual" type="capsule" size="0.012"
        fromto="-0.0952628 0.055 -0.035 -0.389711 0.225 -0.035" material="th_carbon"/>
      <geom name="arm5" class="visual" type="capsule" size="0.012"
        fromto="0 0.11 -0.035 0 0.45 -0.035" material="th_carbon"/>
      <geom name="arm6" class="visual" type="capsule" size="0.012"
        fromto="0.0952628 0.055 -0.035 0.389711 0.225 -0.035" material="th_carbon"/>
      <!-- motors along the tilted rotor axes (centre 22 mm below the hub along the axis) -->
      <geom name="motor1" class="visual" type="cylinder" size="0.026 0.018"
        pos="0.387801 -0.228308 -0.0216658"
        zaxis="0.086824088833465152 0.1503837331804353 0.98480775301220802"
        material="th_motor"/>
      <geom name="motor2" class="visual" type="cylinder" size="0.026 0.018"
        pos="0.00382026 -0.45 -0.0216658" zaxis="-0.17364817766693033 0 0.98480775301220802"
        material="th_motor"/>
      <geom name="motor3" class="visual" type="cylinder" size="0.026 0.018"
        pos="-0.391622 -0.221692 -0.0216658"
        zaxis="0.086824088833465152 -0.1503837331804353 0.98480775301220802"
        material="th_motor"/>
      <geom name="motor4" class="visual" type="cylinder" size="0.026 0.018"
        pos="-0.391622 0.221692 -0.0216658"
        zaxis="0.086824088833465152 0.1503837331804353 0.98480775301220802"
        material="th_motor"/>
      <geom name="motor5" class="visual" type="cylinder" size="0.026 0.018"
        pos="0.00382026 0.45 -0.0216658" zaxis="-0.17364817766693033 0 0.98480775301220802"
        material="th_motor"/>
      <geom name="motor6" class="visual" type="cylinder" size="0.026 0.018"
        pos="0.387801 0.228308 -0.0216658"
        zaxis="0.086824088833465152 -0.1503837331804353 0.98480775301220802"
        material="th_motor"/>
      <!-- propeller discs (15-inch class, assumed) in the tilted rotor planes -->
      <geom name="prop1" class="visual" type="cylinder" size="0.19 0.002"
        pos="0.38971143170299744 -0.225 0"
        zaxis="0.086824088833465152 0.1503837331804353 0.98480775301220802" material="th_cw"/>
      <geom name="prop2" class="visual" type="cylinder" size="0.19 0.002" pos="0 -0.45 0"
        zaxis="-0.17364817766693033 0 0.98480775301220802" material="th_ccw"/>
      <geom name="prop3" class="visual" type="cylinder" size="0.19 0.002"
        pos="-0.38971143170299744 -0.225 0"
        zaxis="0.086824088833465152 -0.1503837331804353 0.98480775301220802" material="th_cw"/>
      <geom name="prop4" class="visual" type="cylinder" size="0.19 0.002"
        pos="-0.38971143170299744 0.225 0"
        zaxis="0.086824088833465152 0.1503837331804353 0.98480775301220802" material="th_ccw"/>
      <geom name="prop5" class="visual" type="cylinder" size="0.19 0.002" pos="0 0.45 0"
        zaxis="-0.17364817766693033 0 0.98480775301220802" material="th_cw"/>
      <geom name="prop6" class="visual" type="cylinder" size="0.19 0.002"
        pos="0.38971143170299744 0.225 0"
        zaxis="0.086824088833465152 -0.1503837331804353 0.98480775301220802" material="th_ccw"/>
      <!-- landing gear: four legs and two skids -->
      <geom name="leg_fr" class="visual" type="capsule" size="0.008"
        fromto="0.1 -0.06 -0.05 0.13 -0.17 -0.31" material="th_carbon"/>
      <geom name="leg_rr" class="visual" type="capsule" size="0.008"
        fromto="-0.1 -0.06 -0.05 -0.13 -0.17 -0.31" material="th_carbon"/>
      <geom name="leg_fl" class="visual" type="capsule" size="0.008"
        fromto="0.1 0.06 -0.05 0.13 0.17 -0.31" material="th_carbon"/>
      <geom name="leg_rl" class="visual" type="capsule" size="0.008"
        fromto="-0.1 0.06 -0.05 -0.13 0.17 -0.31" material="th_carbon"/>
      <geom name="skid_right" class="visual" type="capsule" size="0.01"
        fromto="0.22 -0.17 -0.31 -0.22 -0.17 -0.31" material="th_carbon"/>
      <geom name="skid_left" class="visual" type="capsule" size="0.01"
        fromto="0.22 0.17 -0.31 -0.22 0.17 -0.31" material="th_carbon"/>

      <!-- collision: skids, hub with battery, and the six motors -->
      <geom name="skid_right_collision" class="collision" type="capsule" size="0.01"
        fromto="0.22 -0.17 -0.31 -0.22 -0.17 -0.31"/>
      <geom name="skid_left_collision" class="collision" type="capsule" size="0.01"
        fromto="0.22 0.17 -0.31 -0.22 0.17 -0.31"/>
      <geom name="body_collision" class="collision" type="box" size="0.13 0.13 0.06"
        pos="0 0 -0.06"/>
      <geom name="motor1_collision" class="collision" type="sphere" size="0.03"
        pos="0.389711 -0.225 -0.02"/>
      <geom name="motor2_collision" class="collision" type="sphere" size="0.03"
        pos="0 -0.45 -0.02"/>
      <geom name="motor3_collision" class="collision" type="sphere" size="0.03"
        pos="-0.389711 -0.225 -0.02"/>
      <geom name="motor4_collision" class="collision" type="sphere" size="0.03"
        pos="-0.389711 0.225 -0.02"/>
      <geom name="motor5_collision" class="collision" type="sphere" size="0.03"
        pos="0 0.45 -0.02"/>
      <geom name="motor6_collision" class="collision" type="sphere" size="0.03"
        pos="0.389711 0.225 -0.02"/>

      <!-- imu at the centre of mass, axes = body axes -->
      <site name="imu"/>
      <!--
        Rotor hubs at l = 0.45 m, azimuth -30, -90, -150, 150, 90, 30 deg (rotor 1 front-right,
        numbered clockwise seen from above; SPEC 2.2). Hubs lie in the CoM plane. Thrust axis
        z_i = cos(10 deg) z_B + s_i sin(10 deg) t_i, t_i the counter-clockwise tangent of arm i,
        s_i = +1 for the clockwise rotors 1, 3, 5 and -1 for 2, 4, 6: the tangential thrust then
        yaws the airframe the same way as the rotor's reaction torque.
      -->
      <site name="rotor1" pos="0.38971143170299744 -0.225 0"
        zaxis="0.086824088833465152 0.1503837331804353 0.98480775301220802"/>
      <site name="rotor2" pos="0 -0.45 0"
        zaxis="-0.17364817766693033 0 0.98480775301220802"/>
      <site name="rotor3" pos="-0.38971143170299744 -0.225 0"
        zaxis="0.086824088833465152 -0.1503837331804353 0.98480775301220802"/>
      <site name="rotor4" pos="-0.38971143170299744 0.225 0"
        zaxis="0.086824088833465152 0.1503837331804353 0.98480775301220802"/>
      <site name="rotor5" pos="0 0.45 0"
        zaxis="-0.17364817766693033 0 0.98480775301220802"/>
      <site name="rotor6" pos="0.38971143170299744 0.225 0"
        zaxis="0.086824088833465152 -0.1503837331804353 0.98480775301220802"/>
    </body>
  </worldbody>

  <actuator>
    <!-- gear[5] = +-4.21e-5/1.91e-3 m (seed 001 Table 1), about the rotor axis; + clockwise -->
    <general name="rotor1" class="tilted_hex" site="rotor1" gear="0 0 1 0 0 0.022041884816753926"/>
    <general name="rotor2" class="tilted_hex" site="rotor2" gear="0 0 1 0 0 -0.022041884816753926"/>
    <general name="rotor3" class="tilted_hex" site="rotor3" gear="0 0 1 0 0 0.022041884816753926"/>
    <general name="rotor4" class="tilted_hex" site="rotor4" gear="0 0 1 0 0 -0.022041884816753926"/>
    <general name="rotor5" class="tilted_hex" site="rotor5" gear="0 0 1 0 0 0.022041884816753926"/>
    <general name="rotor6" class="tilted_hex" site="rotor6" gear="0 0 1 0 0 -0.022041884816753926"/>
  </actuator>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
    <framequat name="body_quat" objtype="site" objname="imu"/>
    <framepos name="mocap_pos" objtype="site" objname="imu"/>
    <framelinvel name="mocap_vel" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <!-- thrust per rotor = m g / (6 cos 10 deg) = 7.5 * 9.81 / (6 cos 10 deg) N -->
    <key name="hover" qpos="0 0 1 1 0 0 0"
      ctrl="12.45166882824895 12.45166882824895 12.45166882824895 12.45166882824895 12.45166882824895 12.45166882824895"
      act="12.45166882824895 12.45166882824895 12.45166882824895 12.45166882824895 12.45166882824895 12.45166882824895"/>
  </keyframe>
</mujoco>
