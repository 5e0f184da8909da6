<!-- Humanoid: the classic MuJoCo capsule humanoid (body sizes, masses by density 1000, joint axes and ranges follow
     gymnasium 1.4's envs/mujoco/assets/humanoid.xml, MIT) with two-hinge ankles and box feet added, so that it has
     Isaac Lab's 21 actuated joints in Isaac Lab's grouping (docs/tasks.md, Humanoid):
       lower_waist = abdomen_z, abdomen_y; pelvis = abdomen_x; thigh x / y / z = hip_x, hip_y, hip_z; shin = knee;
       foot = ankle_y, ankle_x; upper_arm = shoulder1, shoulder2; lower_arm = elbow.
     Actuators: torque = Isaac Lab's joint gear x a, a in [-1, 1] (ctrlrange; action scale 1.0), joints ordered as
     the actuators below (= qpos[7:]). Passive joint springs and dampers (stiffness/damping, spring reference 0): Isaac
     Lab's HUMANOID_CFG implicit-PD gains, which act around the zero target; armature 0.01 (its newer asset).
     Contacts: only body-vs-floor (no self-collision), friction 1, condim 3; the feet are boxes (4 contacts each).
     Knee range -160..+5 deg (gymnasium: -160..-2) so the straight standing knee is not counted "at the limit".
     Control: 60 Hz = two 1/120 s implicitfast substeps (Isaac Lab: sim dt 1/120, decimation 2). -->
<mujoco model="humanoid">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.0083333333333333333" integrator="implicitfast" solver="Newton" iterations="8"
          ls_iterations="4" gravity="0 0 -9.81"/>
  <default>
    <joint limited="true" armature="0.01" damping="5" stiffness="10"/>
    <geom contype="0" conaffinity="1" condim="3" friction="1 0.1 0.1" density="1000"/>
    <motor ctrllimited="true" ctrlrange="-1 1"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="50 50 0.1" contype="1" conaffinity="0"/>
    <body name="torso" pos="0 0 1.3">
      <freejoint name="root"/>
      <camera name="view" mode="trackcom" pos="-1.2 -3.6 1.0" xyaxes="0.9138 -0.4061 0 0.1273 0.2864 0.9496"/>  <!-- play.py: follows the torso -->
      <geom name="torso1" type="capsule" fromto="0 -.07 0 0 .07 0" size="0.07"/>
      <geom name="head" type="sphere" pos="0 0 .19" size=".09"/>
      <geom name="uwaist" type="capsule" fromto="-.01 -.06 -.12 -.01 .06 -.12" size="0.06"/>
      <body name="lwaist" pos="-.01 0 -0.260">
        <geom name="lwaist" type="capsule" fromto="0 -.06 0 0 .06 0" size="0.06"/>
        <joint name="abdomen_z" type="hinge" axis="0 0 1" pos="0 0 0.065" range="-45 45" stiffness="20" damping="5"/>
        <joint name="abdomen_y" type="hinge" axis="0 1 0" pos="0 0 0.065" range="-75 30" stiffness="20" damping="5"/>
        <body name="pelvis" pos="0 0 -0.165">
          <joint name="abdomen_x" type="hinge" axis="1 0 0" pos="0 0 0.1" range="-35 35" stiffness="10" damping="5"/>
          <geom name="butt" type="capsule" fromto="-.02 -.07 0 -.02 .07 0" size="0.09"/>
          <body name="right_thigh" pos="0 -0.1 -0.04">
            <joint name="right_hip_x" type="hinge" axis="1 0 0" range="-25 5" stiffness="10" damping="5"/>
            <joint name="right_hip_z" type="hinge" axis="0 0 1" range="-60 35" stiffness="10" damping="5"/>
            <joint name="right_hip_y" type="hinge" axis="0 1 0" range="-110 20" stiffness="20" damping="5"/>
            <geom name="right_thigh1" type="capsule" fromto="0 0 0 0 0.01 -.34" size="0.06"/>
            <body name="right_shin" pos="0 0.01 -0.403">
              <joint name="right_knee" type="hinge" axis="0 -1 0" pos="0 0 .02" range="-160 5" stiffness="5" damping="0.1"/>
              <geom name="right_shin1" type="capsule" fromto="0 0 0 0 0 -.3" size="0.049"/>
              <body name="right_foot" pos="0 0 -0.33">
                <joint name="right_ankle_y" type="hinge" axis="0 1 0" range="-45 45" stiffness="2" damping="1"/>
                <joint name="right_ankle_x" type="hinge" axis="1 0 0" range="-30 30" stiffness="2" damping="1"/>
                <geom name="right_foot" type="box" pos="0.04 0 -0.03" size="0.1 0.045 0.025"/>
              </body>
            </body>
          </body>
          <body name="left_thigh" pos="0 0.1 -0.04">
            <joint name="left_hip_x" type="hinge" axis="-1 0 0" range="-25 5" stiffness="10" damping="5"/>
            <joint name="left_hip_z" type="hinge" axis="0 0 -1" range="-60 35" stiffness="10" damping="5"/>
            <joint name="left_hip_y" type="hinge" axis="0 1 0" range="-110 20" stiffness="20" damping="5"/>
            <geom name="left_thigh1" type="capsule" fromto="0 0 0 0 -0.01 -.34" size="0.06"/>
            <body name="left_shin" pos="0 -0.01 -0.403">
              <joint name="left_knee" type="hinge" axis="0 -1 0" pos="0 0 .02" range="-160 5" stiffness="5" damping="0.1"/>
              <geom name="left_shin1" type="capsule" fromto="0 0 0 0 0 -.3" size="0.049"/>
              <body name="left_foot" pos="0 0 -0.33">
                <joint name="left_ankle_y" type="hinge" axis="0 1 0" range="-45 45" stiffness="2" damping="1"/>
                <joint name="left_ankle_x" type="hinge" axis="-1 0 0" range="-30 30" stiffness="2" damping="1"/>
                <geom name="left_foot" type="box" pos="0.04 0 -0.03" size="0.1 0.045 0.025"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right_upper_arm" pos="0 -0.17 0.06">
        <joint name="right_shoulder1" type="hinge" axis="2 1 1" range="-85 60" stiffness="10" damping="5"/>
        <joint name="right_shoulder2" type="hinge" axis="0 -1 1" range="-85 60" stiffness="10" damping="5"/>
        <geom name="right_uarm1" type="capsule" fromto="0 0 0 .16 -.16 -.16" size="0.04 0.16"/>
        <body name="right_lower_arm" pos=".18 -.18 -.18">
          <joint name="right_elbow" type="hinge" axis="0 -1 1" range="-90 50" stiffness="2" damping="1"/>
          <geom name="right_larm" type="capsule" fromto="0.01 0.01 0.01 .17 .17 .17" size="0.031"/>
          <geom name="right_hand" type="sphere" pos=".18 .18 .18" size="0.04"/>
        </body>
      </body>
      <body name="left_upper_arm" pos="0 0.17 0.06">
        <joint name="left_shoulder1" type="hinge" axis="2 -1 1" range="-60 85" stiffness="10" damping="5"/>
        <joint name="left_shoulder2" type="hinge" axis="0 1 1" range="-60 85" stiffness="10" damping="5"/>
        <geom name="left_uarm1" type="capsule" fromto="0 0 0 .16 .16 -.16" size="0.04 0.16"/>
        <body name="left_lower_arm" pos=".18 .18 -.18">
          <joint name="left_elbow" type="hinge" axis="0 -1 -1" range="-90 50" stiffness="2" damping="1"/>
          <geom name="left_larm" type="capsule" fromto="0.01 -0.01 0.01 .17 -.17 .17" size="0.031"/>
          <geom name="left_hand" type="sphere" pos=".18 -.18 .18" size="0.04"/>
        </body>
      </body>
    </body>
  </worldbody>
  <!-- one motor per joint, in joint (qpos) order; gears: Isaac Lab's joint_gears -->
  <actuator>
    <motor name="abdomen_z" joint="abdomen_z" gear="67.5"/>
    <motor name="abdomen_y" joint="abdomen_y" gear="67.5"/>
    <motor name="abdomen_x" joint="abdomen_x" gear="67.5"/>
    <motor name="right_hip_x" joint="right_hip_x" gear="45"/>
    <motor name="right_hip_z" joint="right_hip_z" gear="45"/>
    <motor name="right_hip_y" joint="right_hip_y" gear="135"/>
    <motor name="right_knee" joint="right_knee" gear="90"/>
    <motor name="right_ankle_y" joint="right_ankle_y" gear="22.5"/>
    <motor name="right_ankle_x" joint="right_ankle_x" gear="22.5"/>
    <motor name="left_hip_x" joint="left_hip_x" gear="45"/>
    <motor name="left_hip_z" joint="left_hip_z" gear="45"/>
    <motor name="left_hip_y" joint="left_hip_y" gear="135"/>
    <motor name="left_knee" joint="left_knee" gear="90"/>
    <motor name="left_ankle_y" joint="left_ankle_y" gear="22.5"/>
    <motor name="left_ankle_x" joint="left_ankle_x" gear="22.5"/>
    <motor name="right_shoulder1" joint="right_shoulder1" gear="67.5"/>
    <motor name="right_shoulder2" joint="right_shoulder2" gear="67.5"/>
    <motor name="right_elbow" joint="right_elbow" gear="45"/>
    <motor name="left_shoulder1" joint="left_shoulder1" gear="67.5"/>
    <motor name="left_shoulder2" joint="left_shoulder2" gear="67.5"/>
    <motor name="left_elbow" joint="left_elbow" gear="45"/>
  </actuator>
</mujoco>
