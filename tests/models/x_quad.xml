<mujoco model="x_quad">
  <!--
    A 1.1 kg X-configuration quadrotor written in the style of MuJoCo Menagerie's drones
    (Skydio X2): plain <motor> actuators on four thrust sites, gear = "0 0 1 0 0 +-c", a free
    joint, an IMU site and the IMU's gyro, accelerometer and orientation sensors. It is not one
    of uav-mj's built-in airframes (models/): the tests fly it as a user's model
    (sim.airframe = a path), through the conversion uav_mj/scene.py applies to such models.

    Design numbers (chosen to differ from the built-ins, plausible for a 450-class frame):
      mass 1.1 kg at the body origin; inertia 0.011, 0.011, 0.020 kg m^2;
      arms at 45 deg to the body axes, hub 0.18 m from the centre (360 mm motor to motor);
      thrust 0..7 N per rotor (thrust/weight 2.6); torque/thrust ratio c = 0.0135 m.
    No motor lag (Menagerie's drones have none); see README "Airframes" for how to add one.
  -->
  <compiler autolimits="true"/>

  <option timestep="0.002"/>

  <default>
    <default class="x_quad">
      <geom mass="0"/>
      <site group="5" size="0.005"/>
      <motor ctrlrange="0 7"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0"/>
      </default>
      <default class="collision">
        <geom group="3"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="x_quad" pos="0 0 0.1" childclass="x_quad">
      <freejoint/>
      <inertial pos="0 0 0" mass="1.1" diaginertia="0.011 0.011 0.020"/>
      <camera name="track" mode="trackcom" pos="-1.0 0 0.5" xyaxes="0 -1 0 0.5 0 1"/>
      <geom class="visual" type="box" size="0.06 0.04 0.02" rgba="0.2 0.2 0.22 1"/>
      <geom class="visual" type="capsule" size="0.008"
        fromto="-0.1273 -0.1273 0.01 0.1273 0.1273 0.01" rgba="0.8 0.15 0.1 1"/>
      <geom class="visual" type="capsule" size="0.008"
        fromto="-0.1273 0.1273 0.01 0.1273 -0.1273 0.01" rgba="0.2 0.2 0.22 1"/>
      <geom class="visual" type="cylinder" size="0.11 0.002" pos="0.1273 0.1273 0.03"
        rgba="0.95 0.35 0.1 0.5"/>
      <geom class="visual" type="cylinder" size="0.11 0.002" pos="-0.1273 0.1273 0.03"
        rgba="0.1 0.65 0.65 0.5"/>
      <geom class="visual" type="cylinder" size="0.11 0.002" pos="-0.1273 -0.1273 0.03"
        rgba="0.95 0.35 0.1 0.5"/>
      <geom class="visual" type="cylinder" size="0.11 0.002" pos="0.1273 -0.1273 0.03"
        rgba="0.1 0.65 0.65 0.5"/>
      <geom class="collision" type="box" size="0.07 0.07 0.03"/>
      <site name="imu"/>
      <!-- 0.18 m * cos 45 deg = 0.1273 m; 1 front-left, 2 rear-left, 3 rear-right, 4 front-right -->
      <site name="thrust1" pos="0.1273 0.1273 0.03"/>
      <site name="thrust2" pos="-0.1273 0.1273 0.03"/>
      <site name="thrust3" pos="-0.1273 -0.1273 0.03"/>
      <site name="thrust4" pos="0.1273 -0.1273 0.03"/>
    </body>
  </worldbody>

  <actuator>
    <!-- clockwise rotors 1, 3: reaction torque along +z (+c); counter-clockwise 2, 4: -c -->
    <motor class="x_quad" name="thrust1" site="thrust1" gear="0 0 1 0 0 0.0135"/>
    <motor class="x_quad" name="thrust2" site="thrust2" gear="0 0 1 0 0 -0.0135"/>
    <motor class="x_quad" name="thrust3" site="thrust3" gear="0 0 1 0 0 0.0135"/>
    <motor class="x_quad" name="thrust4" site="thrust4" gear="0 0 1 0 0 -0.0135"/>
  </actuator>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
    <framequat name="body_quat" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
