<!--
Spring-coupled double inverted pendulum (Karimi 2009; paper "Stability-aware WNCS",
table of simulation parameters), control-non-affine through h(u) = u - u^3/3 (monotone on |u| <= 1, folds back beyond).

Two inverted pendulums hinged about +y, pivots b = 0.4 m apart: pendulum 1 at
x = +b/2, pendulum 2 at x = -b/2 (this ordering gives the paper's signs). Each is a
point mass m = 2 kg at height s = 0.5 m, so j = m s^2 = 0.5 kg m^2 about the hinge (a
1e-6 kg m^2 centroidal inertia keeps MuJoCo's mass matrix valid). A spatial tendon
between sites at height s/2 is the spring: stiffness k' = 2 N/m, rest length
l' = 0.5 m (> b, so the spring is compressed at upright and x0 = 0 needs a holding
torque). Gravity g' = 10, contact off, no damping. Theta > 0 tips a pendulum towards +x.

The motors are linear (torque = ctrl); the transmission h is applied by wncs_mj before
the control reaches MuJoCo. Declared in <custom> (read by wncs_mj.plants):
  transmission        h(u)
  control_period_s    one control step (physics sub-steps timestep)
  target_state        x0 = [theta1, dtheta1, theta2, dtheta2]
  state_weights       diag Q (paper: diag(20, 0.01, 5, 0.01))
  control_weights     diag R (the paper's B = 0.001 I)
  control_low/high    admissible controller output u, before h: [-2, 2] spans the
                      monotone branch |u| <= 1 and the fold beyond it (h(2) = -2/3), so
                      learned models must know that torque falls and flips there
  initial_state_low/high   evaluation's initial-state box. The torque authority is
                      |h| <= 2/3 Nm against m g s sin(theta) = 10 sin(theta) Nm, so only
                      states within a few hundredths of a rad are catchable: angles
                      within 0.03 rad, rates within 0.03 rad/s. Checked (tests/test_plants.py):
                      the LQR of the linearisation (paper's Q, R), saturated at the
                      monotone control limits, catches every corner of this box (and of the
                      box scaled 1.5x); at 3x it loses most corners.
  divergence_bound    |x - x0| beyond this => diverged (0.5 rad: gravity torque 4.8 Nm,
                      seven times the authority; 5 rad/s)
  settle_tolerance    is_stabilised: every |x - x0| within this over the last 10% of steps
-->
<mujoco model="double_pendulum_cubic">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" gravity="0 0 -10" integrator="RK4">
    <flag contact="disable"/>
  </option>

  <custom>
    <text name="transmission" data="cubic"/>
    <numeric name="control_period_s" data="0.02"/>
    <numeric name="target_state" data="0 0 0 0"/>
    <numeric name="state_weights" data="20 0.01 5 0.01"/>
    <numeric name="control_weights" data="0.001 0.001"/>
    <numeric name="control_low" data="-2 -2"/>
    <numeric name="control_high" data="2 2"/>
    <numeric name="initial_state_low" data="-0.03 -0.03 -0.03 -0.03"/>
    <numeric name="initial_state_high" data="0.03 0.03 0.03 0.03"/>
    <numeric name="divergence_bound" data="0.5 5 0.5 5"/>
    <numeric name="settle_tolerance" data="0.01 0.05 0.01 0.05"/>
  </custom>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" mass="0"/>
  </default>

  <worldbody>
    <light name="top" pos="0 -1 2" dir="0 1 -1"/>
    <geom name="base" type="box" pos="0 0 -0.03" size="0.35 0.05 0.03" rgba="0.4 0.4 0.4 1"/>
    <camera name="front" pos="0 -2 0.3" xyaxes="1 0 0 0 0 1"/>
    <body name="pendulum1" pos="0.2 0 0">
      <joint name="theta1" type="hinge" axis="0 1 0" damping="0"/>
      <inertial pos="0 0 0.5" mass="2" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="rod1" type="capsule" fromto="0 0 0 0 0 0.5" size="0.01" rgba="0.2 0.4 0.8 1"/>
      <geom name="bob1" type="sphere" pos="0 0 0.5" size="0.04" rgba="0.2 0.4 0.8 1"/>
      <site name="spring1" pos="0 0 0.25" size="0.015"/>
    </body>
    <body name="pendulum2" pos="-0.2 0 0">
      <joint name="theta2" type="hinge" axis="0 1 0" damping="0"/>
      <inertial pos="0 0 0.5" mass="2" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="rod2" type="capsule" fromto="0 0 0 0 0 0.5" size="0.01" rgba="0.8 0.4 0.2 1"/>
      <geom name="bob2" type="sphere" pos="0 0 0.5" size="0.04" rgba="0.8 0.4 0.2 1"/>
      <site name="spring2" pos="0 0 0.25" size="0.015"/>
    </body>
  </worldbody>

  <tendon>
    <spatial name="spring" stiffness="2" springlength="0.5" width="0.005" rgba="0.3 0.8 0.3 1">
      <site site="spring1"/>
      <site site="spring2"/>
    </spatial>
  </tendon>

  <actuator>
    <motor name="u1" joint="theta1" gear="1" ctrllimited="false"/>
    <motor name="u2" joint="theta2" gear="1" ctrllimited="false"/>
  </actuator>
</mujoco>
