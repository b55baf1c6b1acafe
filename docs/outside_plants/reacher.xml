<mujoco model="reacher">
  <!-- gymnasium's reacher in small: one actuated hinge, and the target on two unactuated
       slides (target_x, target_y). No controller can move the target, so the oracle's LQR
       is impossible; wncs evaluate names the two joints and keeps the other methods'
       results (tests/test_evaluate_cli.py, tools/failure_cases.py). -->
  <option timestep="0.01" gravity="0 0 0"/>
  <worldbody>
    <body name="arm" pos="0 0 0.1"><joint name="joint0" type="hinge" axis="0 0 1" damping="1"/>
      <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" mass="0.1"/></body>
    <body name="target" pos="0.1 0.1 0.1">
      <joint name="target_x" type="slide" axis="1 0 0" limited="true" range="-0.27 0.27"/>
      <joint name="target_y" type="slide" axis="0 1 0" limited="true" range="-0.27 0.27"/>
      <geom type="sphere" size="0.01" mass="0.01" contype="0" conaffinity="0"/></body>
  </worldbody>
  <actuator><motor name="m0" joint="joint0" ctrllimited="true" ctrlrange="-1 1"/></actuator>
</mujoco>
