<!-- Pendubot (Spong): two-link planar arm, only the SHOULDER is actuated.
     Same links, angles, rates and integrator as acrobot.xml (uniform rods, m = 1 kg, l = 1 m, I_com = m l^2 / 12,
     qpos = 0 upright, hanging down is theta1 = pi; 60 Hz control, two 1/120 s semi-implicit Euler substeps; no joint damping).
     Torque bound 14 N m on the shoulder (ctrl in [-1, 1] times gear 14, clamped by MuJoCo): holding link 1
     horizontal needs 14.7 N m with link 2 hanging (19.6 N m with the arm straight), so the arm cannot be lifted
     directly and swing-up must pump energy. (With 8 and 12 N m, PPO's exploration never left the bottom on the
     CPU budget; see README.)
     Joint speeds are clamped by ppo_stabilize.py after every control step (20 rad/s hinges, 10 m/s cart; a
     PhysX-style max joint velocity): without damping, pumping spins the links up without bound and the integrator
     blows up. The clamp acts only far from the success set (< 0.5 rad/s). -->
<mujoco model="pendubot">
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
    <motor name="shoulder_torque" joint="shoulder" gear="14" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
