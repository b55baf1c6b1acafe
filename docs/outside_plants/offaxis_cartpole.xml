<mujoco model="offaxis-cartpole">
  <!-- A cart-pole in the style of dm_control's suite/cartpole.xml whose pole geom sits
       1 mm off the hinge axis, so the rest pose qpos0 is not an equilibrium. Nothing is
       declared: wncs finds the upright (theta = -atan(0.002)) and defaults the rest. -->
  <option timestep="0.01" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="cart" pos="0 0 1">
      <joint name="slider" type="slide" limited="true" axis="1 0 0" range="-1.8 1.8" damping="5e-4"/>
      <geom name="cart" type="box" size="0.2 0.15 0.1" mass="1"/>
      <body name="pole">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="2e-6"/>
        <geom name="pole" type="capsule" fromto="0.001 0 0 0.001 0 1" size="0.045" mass="0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="slide" joint="slider" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
