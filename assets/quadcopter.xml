<!-- Quadcopter: a Crazyflie-2-sized rigid body driven as Isaac Lab's Isaac-Quadcopter-Direct-v0 drives it:
     one body thrust along body z plus three body moments, applied at the centre of mass (no per-rotor geometry).
     Mass and inertia: menagerie cf2.xml (0.027 kg, diaginertia 2.3951e-5 2.3951e-5 3.2347e-5).
     Action a in [-1, 1]^4 (MJCF ctrlrange clamps):
       thrust = thrust_to_weight 1.9 x m g x (a0 + 1) / 2  (affine actuator: gain = bias = 0.95 m g = 0.25161 N),
       moment_i = moment_scale 0.01 N m x a_i            (Isaac Lab's constants).
     Hover: a0 = 2 / 1.9 - 1 = 0.052632. No aerodynamic drag: the quadcopter is a low-dissipation plant.
     Control: 50 Hz, four 1/200 s Euler substeps. A floor plane at z = 0 (the only contact: one box on the body),
     so a crash is never terminal: the vehicle stays where it fell and keeps receiving its (poor) r0.
     qpos = [x y z qw qx qy qz]; qvel = [world linear velocity, body angular velocity] (MuJoCo free joint). -->
<mujoco model="quadcopter">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.005" integrator="Euler" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="10 10 0.1" contype="1" conaffinity="0"/>
    <body name="body" pos="0 0 0.5">
      <freejoint name="root"/>
      <camera name="view" mode="trackcom" pos="0 -1.2 0.45" xyaxes="1 0 0 0 0.3511 0.9363"/>  <!-- play.py: follows the body -->
      <inertial pos="0 0 0" mass="0.027" diaginertia="2.3951e-5 2.3951e-5 3.2347e-5"/>
      <geom name="hull" type="box" size="0.04 0.04 0.012" contype="0" conaffinity="1" mass="0"/>
      <site name="thrust" pos="0 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <general name="body_thrust" site="thrust" gear="0 0 1 0 0 0" ctrllimited="true" ctrlrange="-1 1"
             gainprm="0.2516265" biastype="affine" biasprm="0.2516265 0 0"/>
    <motor name="x_moment" site="thrust" gear="0 0 0 0.01 0 0" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="y_moment" site="thrust" gear="0 0 0 0 0.01 0" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="z_moment" site="thrust" gear="0 0 0 0 0 0.01" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
