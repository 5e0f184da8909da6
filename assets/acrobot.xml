<!-- Acrobot (Spong): two-link planar arm, only the ELBOW is actuated.
     Links: uniform rods, m = 1 kg, l = 1 m, centre of mass at 0.5 m, I_com = m l^2 / 12.
     Joint angles: qpos = 0 is upright (link pointing along +z); hanging down is theta1 = pi.
     theta1 = shoulder (absolute angle of link 1), theta2 = elbow (relative), theta2a = theta1 + theta2.
     Control: 60 Hz, two 1/120 s semi-implicit Euler substeps. No joint damping (the paper's low-dissipation setting).
     Torque bound 6 N m on the elbow (ctrl in [-1, 1] times gear 6, clamped by MuJoCo):
     the shoulder is passive, so swing-up must pump energy through link coupling;
     6 N m is enough to hold link 2 horizontal (m g lc = 4.9 N m) but the arm cannot be lifted directly.
     Joint speeds are clamped by ppo_stabilize.py after every control step (20 rad/s hinges, 10 m/s cart; a
     PhysX-style max joint velocity): without damping, pumping spins the links up without bound and the integrator
     blows up. The clamp acts only far from the success set (< 0.5 rad/s). -->
<mujoco model="acrobot">
  <compiler angle="radian"/>
  <option timestep="0.008333333333333333" integrator="Euler" gravity="0 0 -9.81"/>
  <worldbody>
    <camera name="view" pos="0 -5.2 0" xyaxes="1 0 0 0 0 1"/>  <!-- play.py: fixed, faces the swing plane -->
    <body name="link1" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0"/>
      <inertial pos="0 0 0.5" mass="1" diaginertia="0.083333333333333 0.083333333333333 0.0001"/>
      <geom type="capsule" fromto="0 0 0 0 0 1" size="0.04" contype="0" conaffinity="0" mass="0"/>
      <body name="link2" pos="0 0 1">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0"/>
        <inertial pos="0 0 0.5" mass="1" diaginertia="0.083333333333333 0.083333333333333 0.0001"/>
        <geom type="capsule" fromto="0 0 0 0 0 1" size="0.04" contype="0" conaffinity="0" mass="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="elbow_torque" joint="elbow" gear="6" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
