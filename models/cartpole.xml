<!--
Cartpole with the OpenAI gym CartPole constants, continuous force, identity
transmission (control-affine).

Cart 1.0 kg on a frictionless slider along x; pole 0.1 kg, uniform rod of length
1.0 m hinged on the cart about +y (centre of mass at the half-length l = 0.5 m,
centroidal inertia m L^2 / 12, so m l^2 4/3 about the hinge, as gym assumes).
Gravity 9.8, force = 10 u (gym's force_mag; the motor gear), no friction, contact off.
theta > 0 tips the pole towards +x. State [x, dx, theta, dtheta].

Declared in <custom> (read by wncs_mj.plants):
  transmission        identity
  control_period_s    0.02 s (gym's tau)
  target_state        upright, cart at the origin, at rest
  state_weights       diag Q = (1, 0.1, 10, 0.1): the pole angle matters most, the cart
                      position keeps the cart on its 2.4 m track, rates lightly penalised
  control_weights     R = 0.01 (u is dimensionless in [-1, 1]; a full 10 N push costs
                      as much as a 0.03 rad lean)
  control_low/high    [-1, 1] (the motor's ctrlrange)
  initial_state_low/high   gym's reset box: every entry uniform in [-0.05, 0.05]
  divergence_bound    gym's termination: |x| > 2.4 m or |theta| > 12 deg (0.2094 rad);
                      rates beyond 10 m/s or 10 rad/s
  settle_tolerance    is_stabilised: |x| < 0.2 m, |theta| < 0.02 rad, rates < 0.2 over the
                      last 10% of steps
-->
<mujoco model="cartpole">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" gravity="0 0 -9.8" integrator="RK4">
    <flag contact="disable"/>
  </option>

  <custom>
    <text name="transmission" data="identity"/>
    <numeric name="control_period_s" data="0.02"/>
    <numeric name="target_state" data="0 0 0 0"/>
    <numeric name="state_weights" data="1 0.1 10 0.1"/>
    <numeric name="control_weights" data="0.01"/>
    <numeric name="initial_state_low" data="-0.05 -0.05 -0.05 -0.05"/>
    <numeric name="initial_state_high" data="0.05 0.05 0.05 0.05"/>
    <numeric name="divergence_bound" data="2.4 10 0.20943951 10"/>
    <numeric name="settle_tolerance" data="0.2 0.2 0.02 0.2"/>
  </custom>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" mass="0"/>
  </default>

  <worldbody>
    <light name="top" pos="0 -2 3" dir="0 1 -1"/>
    <camera name="front" pos="0 -4 0.5" xyaxes="1 0 0 0 0 1"/>
    <geom name="rail" type="capsule" fromto="-2.4 0 0 2.4 0 0" size="0.01" rgba="0.4 0.4 0.4 1"/>
    <body name="cart" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0" damping="0"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="cart" type="box" size="0.2 0.1 0.06" rgba="0.3 0.3 0.8 1"/>
      <body name="pole" pos="0 0 0">
        <joint name="theta" type="hinge" axis="0 1 0" damping="0"/>
        <inertial pos="0 0 0.5" mass="0.1" diaginertia="0.0083333333 0.0083333333 1e-6"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 1.0" size="0.02" rgba="0.8 0.5 0.2 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="force" joint="x" gear="10" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
