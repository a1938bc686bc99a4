<!--
  quadpend truth plant: a quadrotor with an inverted pendulum balanced on it.

  The numbers in this file are the `physical` preset (Mueller & D'Andrea hardware): sim/params.py
  reads them from here (QuadParams.from_mjcf) and every other preset is expressed as overrides that
  sim/model.py applies through MjSpec before compiling. Do not restate these numbers in Python.

  Frames: world is z-up (ENU-like, x forward). The vehicle body frame has its origin at the vehicle's
  centre of mass; rotors 1 and 2 sit on the +x and -x arm (the pitch pair), rotors 3 and 4 on the -y
  and +y arm (the roll pair). Each thrust actuator pushes along body +z at its arm tip and applies a
  yaw reaction torque gear[5] * thrust (N*m per N): -kappa for rotors 1 and 2, +kappa for 3 and 4.
  ctrl is the absolute rotor thrust in newtons; ctrlrange is the physical per-rotor thrust range.

  The pendulum hangs on a ball joint at the vehicle's centre of mass. It is a point mass at distance
  L = 0.565 m along the rod (tiny radius of gyration, so that its dynamics are those of the paper's
  point-mass model); the visual rod is 1.15 m long.
-->
<mujoco model="quadpend">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="RK4" gravity="0 0 -9.81">
    <!-- The model has no contacts, joint limits, springs, dampers or equalities: skipping their
         passes is ~10 % faster and changes nothing. autoreset is off so a diverging run shows NaN
         instead of silently restarting. -->
    <flag contact="disable" constraint="disable" spring="disable" damper="disable"
          frictionloss="disable" limit="disable" equality="disable" island="disable" autoreset="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <site group="3"/>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 5" dir="0 0 -1" directional="true"/>
    <body name="vehicle" pos="0 0 0">
      <freejoint name="vehicle_free"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="3.2e-3 3.2e-3 5.5e-3"/>
      <geom name="vehicle_hub" type="box" size="0.04 0.04 0.015" rgba="0.2 0.2 0.25 1"/>
      <geom name="arm_x" type="capsule" fromto="-0.17 0 0 0.17 0 0" size="0.008" rgba="0.3 0.3 0.35 1"/>
      <geom name="arm_y" type="capsule" fromto="0 -0.17 0 0 0.17 0" size="0.008" rgba="0.3 0.3 0.35 1"/>
      <site name="rotor_1_site" pos="0.17 0 0"/>
      <site name="rotor_2_site" pos="-0.17 0 0"/>
      <site name="rotor_3_site" pos="0 -0.17 0"/>
      <site name="rotor_4_site" pos="0 0.17 0"/>
      <geom name="rotor_1" type="cylinder" pos="0.17 0 0.01" size="0.06 0.004" rgba="0.85 0.3 0.2 0.6"/>
      <geom name="rotor_2" type="cylinder" pos="-0.17 0 0.01" size="0.06 0.004" rgba="0.85 0.3 0.2 0.6"/>
      <geom name="rotor_3" type="cylinder" pos="0 -0.17 0.01" size="0.06 0.004" rgba="0.2 0.5 0.85 0.6"/>
      <geom name="rotor_4" type="cylinder" pos="0 0.17 0.01" size="0.06 0.004" rgba="0.2 0.5 0.85 0.6"/>
      <body name="pendulum" pos="0 0 0">
        <joint name="pendulum_ball" type="ball"/>
        <inertial pos="0 0 0.565" mass="0.025" diaginertia="2.5e-10 2.5e-10 2.5e-10"/>
        <geom name="pendulum_rod" type="capsule" fromto="0 0 0 0 0 1.15" size="0.005" rgba="0.9 0.8 0.2 1"/>
        <geom name="pendulum_tip" type="sphere" pos="0 0 1.15" size="0.015" rgba="0.9 0.5 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="thrust_1" site="rotor_1_site" gear="0 0 1 0 0 -0.0169" ctrlrange="0.2 3.8"/>
    <general name="thrust_2" site="rotor_2_site" gear="0 0 1 0 0 -0.0169" ctrlrange="0.2 3.8"/>
    <general name="thrust_3" site="rotor_3_site" gear="0 0 1 0 0 0.0169" ctrlrange="0.2 3.8"/>
    <general name="thrust_4" site="rotor_4_site" gear="0 0 1 0 0 0.0169" ctrlrange="0.2 3.8"/>
  </actuator>

  <!-- The pendulum's axis in the world frame: its z component is the cosine of the tilt the fall check
       tests at every physics step (a rollout returns it per step in C). -->
  <sensor>
    <framezaxis name="pendulum_axis_W" objtype="body" objname="pendulum"/>
    <!-- The force each thrust actuator applies (after the motor lag and MuJoCo's ctrlrange clamp, before
         the gear, i.e. before a rotor fault's gain): what the trajectory's thrust_N is made from. -->
    <actuatorfrc name="thrust_1_force" actuator="thrust_1"/>
    <actuatorfrc name="thrust_2_force" actuator="thrust_2"/>
    <actuatorfrc name="thrust_3_force" actuator="thrust_3"/>
    <actuatorfrc name="thrust_4_force" actuator="thrust_4"/>
  </sensor>
</mujoco>
