"""Why the planar tasks clamp joint speeds: bang-bang pumping (torque along the motion) on the undamped MJCFs.

  python analysis/runaway_spin.py

For each model, 10 s of a pumping controller at the task's 60 Hz / two-substep rate, with MuJoCo's Euler and RK4
integrators, without a clamp, with the 20 rad/s (10 m/s cart) clamp of ppo_stabilize.py, and with the 200 rad/s
hinge clamp of the sensitivity check `--speed-limit 200`. Prints the largest joint speed.
RK4 is the accurate integrator: its unclamped speeds are what torque-limited pumping can reach in 10 s; Euler's
far larger ones (pendubot) are the integrator's energy gain. So 200 rad/s is above every RK4 speed here and still
stops Euler's blow-up.
"""

import os

import mujoco
import numpy as np

import ppo_stabilize as ps
from stabilize_utils import ASSETS

for name in ("acrobot", "pendubot", "cartpole", "double_cartpole"):
    task = ps.TASKS[name]
    for integrator in ("Euler", "RK4"):
        for clamp in ("off", "on", "200"):
            xml = (
                open(os.path.join(ASSETS, task.xml)).read().replace('integrator="Euler"', f'integrator="{integrator}"')
            )
            m = mujoco.MjModel.from_xml_string(xml)
            d = mujoco.MjData(m)
            qpos, qvel, _ = ps.start_bank(task, 1)
            d.qpos[:], d.qvel[:] = qpos[0], qvel[0]
            dof = m.jnt_dofadr[m.actuator_trnid[0, 0]]
            fastest, warnings = 0.0, 0
            for k in range(600):
                d.ctrl[0] = 1.0 if d.qvel[dof] >= 0 else -1.0
                for _ in range(2):
                    mujoco.mj_step(m, d)
                if clamp != "off":
                    limit = task.speed_limit.copy()
                    if clamp == "200":
                        limit[list(task.hinge_dofs)] = 200.0
                    np.clip(d.qvel, -limit, limit, out=d.qvel)
                fastest = max(fastest, float(np.abs(d.qvel).max()))
            warnings = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
            print(
                f"{name:16s} {integrator:5s} clamp={clamp:3s} max |qvel| = {fastest:12.1f}"
                f"  bad-acceleration warnings: {warnings}"
            )
