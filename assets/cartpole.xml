<!-- Cartpole: cart on a rail (prismatic x), passive pole (hinge y), pole swing-up.
     Cart: 1 kg. Pole: uniform rod m = 0.5 kg, l = 1 m, centre of mass 0.5 m, I_com = m l^2 / 12.
     qpos = [cart x, pole angle]; pole angle 0 is upright, hanging down is pi.
     Rail: the cart is kept on it by a joint limit at +-2.4 m (a constraint, not a termination: the reward is negative
     near hanging down, so a termination would teach the agent to terminate).
     Control: 60 Hz, two 1/120 s semi-implicit Euler substeps, no damping.
     Force bound 10 N (ctrl in [-1, 1] times gear 10): the cart's acceleration is at most 10/1.5 = 6.7 m/s^2 < g,
     so the pole cannot be flipped up in one push and the swing-up must pump energy.
     Joint speeds are clamped by ppo_stabilize.py after every control step (20 rad/s hinges, 10 m/s cart; a
     PhysX-style max joint velocity): without damping, pumping spins the links up without bound and the integrator
     blows up. The clamp acts only far from the success set (< 0.5 rad/s). -->
<mujoco model="cartpole">
  <compiler angle="radian"/>
  <option timestep="0.008333333333333333" integrator="Euler" gravity="0 0 -9.81"/>
  <worldbody>
    <camera name="view" pos="0 -4.6 0" xyaxes="1 0 0 0 0 1"/>  <!-- play.py: fixed, the whole rail -->
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" limited="true" range="-2.4 2.4" damping="0"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <geom type="box" size="0.15 0.1 0.05" contype="0" conaffinity="0" mass="0"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="0"/>
        <inertial pos="0 0 0.5" mass="0.5" diaginertia="0.041666666666667 0.041666666666667 0.0001"/>
        <geom type="capsule" fromto="0 0 0 0 0 1" size="0.03" contype="0" conaffinity="0" mass="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="cart_force" joint="slider" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
