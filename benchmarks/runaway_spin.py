"""Why the planar tasks clamp joint speeds: bang-bang pumping (torque along the motion) on the undamped MJCFs.

  python benchmarks/runaway_spin.py

For each model, 10 s of a pumping controller at the task's 60 Hz / two-substep rate, with MuJoCo's Euler and RK4
integrators, without and with the 20 rad/s (10 m/s cart) clamp of ppo_stabilize.py. Prints the largest joint speed.
"""
import os
import sys

import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import ppo_stabilize as ps  # noqa: E402

for name in ("acrobot", "pendubot", "cartpole", "double_cartpole"):
    task = ps.TASKS[name]
    for integrator in ("Euler", "RK4"):
        for clamp in (False, True):
            xml = open(os.path.join(ps.ASSETS, task.xml)).read().replace('integrator="Euler"',
                                                                         f'integrator="{integrator}"')
            m = mujoco.MjModel.from_xml_string(xml)
            d = mujoco.MjData(m)
            qpos, qvel, _ = ps.eval_bank(task, 1)
            d.qpos[:], d.qvel[:] = qpos[0], qvel[0]
            dof = m.jnt_dofadr[m.actuator_trnid[0, 0]]
            fastest, warnings = 0.0, 0
            for k in range(600):
                d.ctrl[0] = 1.0 if d.qvel[dof] >= 0 else -1.0
                for _ in range(2):
                    mujoco.mj_step(m, d)
                if clamp:
                    np.clip(d.qvel, -task.speed_limit, task.speed_limit, out=d.qvel)
                fastest = max(fastest, float(np.abs(d.qvel).max()))
            warnings = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
            print(f"{name:16s} {integrator:5s} clamp={'on ' if clamp else 'off'} max |qvel| = {fastest:12.1f}"
                  f"  bad-acceleration warnings: {warnings}")
