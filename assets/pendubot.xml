<!-- Pendubot (Spong): two-link planar arm, only the SHOULDER is actuated.
     Same links, angles, rates and integrator as acrobot.xml (uniform rods, m = 1 kg, l = 1 m, I_com = m l^2 / 12,
     qpos = 0 upright, hanging down is theta1 = pi; no joint damping).
     Torque bound 8 N m on the shoulder (ctrl in [-1, 1] times gear 8, clamped by MuJoCo):
     holding the straight arm horizontal needs 19.6 N m and even the folded arm needs 9.8 N m, so the arm cannot be
     lifted directly and swing-up must pump energy; 8 N m is still far more than balancing upright needs. -->
<mujoco model="pendubot">
  <compiler angle="radian"/>
  <option timestep="0.008333333333333333" integrator="Euler" gravity="0 0 -9.81"/>
  <worldbody>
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
    <motor name="shoulder_torque" joint="shoulder" gear="8" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
