"""The Franka Panda's geometry, as the Franka task uses it (Isaac-Reach-Franka-v0; assets/franka.xml is its MuJoCo
model): Franka's modified-DH forward kinematics of the hand, the joint and speed limits, and Isaac Lab's default
posture. Backend-neutral, as the task formulas: numpy float64 arrays or torch float32 tensors (stabilize_utils.arrays).
"""

from typing import Tuple

import numpy as np

from stabilize_utils.arrays import Array, constant_like, namespace, zeros_like

# Panda forward kinematics: modified DH (Craig), T_i = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i),
# rows (a_{i-1}, d_i, alpha_{i-1}) for joints 1-7 (Franka's modified-DH table, docs/tasks.md); then the flange
# (d = 0.107) and the hand, which is yawed -45 degrees about the flange z (menagerie's panda_hand frame, Isaac
# Lab's end-effector body).
PANDA_DH = np.array(
    [
        [0.0, 0.333, 0.0],
        [0.0, 0.0, -np.pi / 2],
        [0.0, 0.316, np.pi / 2],
        [0.0825, 0.0, np.pi / 2],
        [-0.0825, 0.384, -np.pi / 2],
        [0.0, 0.0, np.pi / 2],
        [0.088, 0.0, np.pi / 2],
    ]
)
PANDA_FLANGE, PANDA_HAND_YAW = 0.107, -np.pi / 4
PANDA_DEFAULT = np.array([0.0, -0.569, 0.0, -2.810, 0.0, 3.037, 0.741])  # Isaac Lab FRANKA_PANDA_CFG
PANDA_LIMITS = np.array(
    [
        [-2.8973, 2.8973],
        [-1.7628, 1.7628],
        [-2.8973, 2.8973],
        [-3.0718, -0.0698],
        [-2.8973, 2.8973],
        [-0.0175, 3.7525],
        [-2.8973, 2.8973],
    ]
)
PANDA_MAX_SPEED = np.array([2.175] * 4 + [2.61] * 3)  # rad/s, franka_ros (Isaac Lab 2.x velocity limits)


PANDA_ROT_X = [  # RotX(alpha_{i-1}) of each DH row
    np.array([[1, 0, 0], [0, np.cos(alpha), -np.sin(alpha)], [0, np.sin(alpha), np.cos(alpha)]])
    for alpha in PANDA_DH[:, 2]
]
PANDA_HAND_ROT = np.array(  # RotZ(PANDA_HAND_YAW)
    [
        [np.cos(PANDA_HAND_YAW), -np.sin(PANDA_HAND_YAW), 0.0],
        [np.sin(PANDA_HAND_YAW), np.cos(PANDA_HAND_YAW), 0.0],
        [0.0, 0.0, 1.0],
    ]
)


def panda_hand_pose(q: Array) -> Tuple[Array, Array]:
    """Hand position (N, 3) and rotation (N, 3, 3) in the base frame, for joint angles q (N, 7)."""
    xp, n = namespace(q), q.shape[0]
    rot, pos = xp.tile(constant_like(q, np.eye(3)[None]), (n, 1, 1)), zeros_like(q, (n, 3))
    rot_z = zeros_like(q, (n, 3, 3))  # RotZ(theta_i), filled in place per joint (fewer ops than stacking; no autograd)
    rot_z[:, 2, 2] = 1.0
    for i, (a, d, _) in enumerate(PANDA_DH.tolist()):
        theta = q[:, i]
        ct, st = xp.cos(theta), xp.sin(theta)
        rot_z[:, 0, 0], rot_z[:, 0, 1], rot_z[:, 1, 0], rot_z[:, 1, 1] = ct, -st, st, ct
        pos = pos + rot @ constant_like(q, [a, 0.0, 0.0])  # TransX(a) after the previous frame
        rot = rot @ constant_like(q, PANDA_ROT_X[i]) @ rot_z
        pos = pos + rot[:, :, 2] * d  # TransZ(d)
    pos = pos + rot[:, :, 2] * PANDA_FLANGE
    return pos, rot @ constant_like(q, PANDA_HAND_ROT)
