<!-- Franka Emika Panda, meshless, for Franka Reach (Isaac-Reach-Franka-v0 as the paper used it). Written from
     Franka's published data (docs/tasks.md): menagerie panda.xml link frames (= the modified-DH table of Franka's docs),
     franka_ros joint limits and inertials (Gaz et al. 2019). No meshes and no collision geometry: the task needs no
     contacts (Isaac Lab's self-collisions are left out). The hand is one rigid body (hand 0.73 kg + two 0.015 kg
     fingers, fingers fixed); its origin, site "hand", is the end effector (Isaac Lab's panda_hand).
     Joints: armature 0.1 (menagerie), no joint damping: the only dissipation is the servo's derivative gain.
     Actuators: Isaac Lab's implicit joint PD, stiffness 80, damping 4 (all seven joints), effort limits 87 / 12 N m,
     driven by the policy as JointPositionAction(scale 0.5, use_default_offset): target = q_default + 0.5 a, i.e.
     force = 80 (q_default + 0.5 a - q) - 4 qdot, written as an affine general actuator (gain 40, bias
     [80 q_default, -80, -4]). ctrlrange maps the targets onto the joint range (targets beyond a limit are clamped).
     Default posture (Isaac Lab FRANKA_PANDA_CFG): 0 -0.569 0 -2.810 0 3.037 0.741.
     Control: 30 Hz, two 1/60 s implicitfast substeps (Isaac Lab: sim dt 1/60, decimation 2). No floor. -->
<mujoco model="franka_panda">
  <compiler angle="radian"/>
  <option timestep="0.016666666666666666" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <joint type="hinge" axis="0 0 1" armature="0.1" damping="0" limited="true"/>
    <geom type="capsule" size="0.04" contype="0" conaffinity="0" mass="0"/>
  </default>
  <worldbody>
    <camera name="view" pos="1.587 -1.156 0.9545" xyaxes="0.6402 0.7682 0 -0.168 0.14 0.9758"/>  <!-- play.py: fixed -->
    <body name="link0">
      <inertial pos="-0.041018 -0.00014 0.049974" mass="0.629769" fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <body name="link1" pos="0 0 0.333">
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684" fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1" range="-2.8973 2.8973"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926" fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604" fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3" range="-2.8973 2.8973"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895" fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946" fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" range="-2.8973 2.8973"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555" fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522" fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <body name="hand" pos="0 0 0.107" quat="0.92387953251 0 0 -0.38268343237">
                      <inertial pos="-0.01 0 0.03" mass="0.76" diaginertia="0.001 0.0025 0.0017"/>
                      <site name="hand" pos="0 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <general name="servo1" joint="joint1" ctrllimited="true" ctrlrange="-5.79460 5.79460" forcelimited="true" forcerange="-87 87" gainprm="40" biastype="affine" biasprm="0.0000 -80 -4"/>
    <general name="servo2" joint="joint2" ctrllimited="true" ctrlrange="-2.38760 4.66360" forcelimited="true" forcerange="-87 87" gainprm="40" biastype="affine" biasprm="-45.5200 -80 -4"/>
    <general name="servo3" joint="joint3" ctrllimited="true" ctrlrange="-5.79460 5.79460" forcelimited="true" forcerange="-87 87" gainprm="40" biastype="affine" biasprm="0.0000 -80 -4"/>
    <general name="servo4" joint="joint4" ctrllimited="true" ctrlrange="-0.52360 5.48040" forcelimited="true" forcerange="-87 87" gainprm="40" biastype="affine" biasprm="-224.8000 -80 -4"/>
    <general name="servo5" joint="joint5" ctrllimited="true" ctrlrange="-5.79460 5.79460" forcelimited="true" forcerange="-12 12" gainprm="40" biastype="affine" biasprm="0.0000 -80 -4"/>
    <general name="servo6" joint="joint6" ctrllimited="true" ctrlrange="-6.10900 1.43100" forcelimited="true" forcerange="-12 12" gainprm="40" biastype="affine" biasprm="242.9600 -80 -4"/>
    <general name="servo7" joint="joint7" ctrllimited="true" ctrlrange="-7.27660 4.31260" forcelimited="true" forcerange="-12 12" gainprm="40" biastype="affine" biasprm="59.2800 -80 -4"/>
  </actuator>
</mujoco>
