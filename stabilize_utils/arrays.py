"""The task formulas' backend-neutral arrays: every formula takes its namespace from its inputs, numpy float64 arrays
(--sim mujoco) or torch float32 tensors (--sim warp), through the array API."""

from typing import Any, Dict, NamedTuple, Optional

import array_api_compat
import numpy as np
import torch

Array = Any  # a numpy ndarray or a torch tensor; every formula below takes its namespace from its inputs


# On torch, Python-scalar bounds go to clip, never to maximum/minimum: array_api_compat copies a scalar argument of
# those to the device, a host sync at every step on a GPU.
def namespace(x: Array):
    """The array namespace of x: numpy itself (array-API compatible since numpy 2) or array_api_compat's torch."""
    return np if isinstance(x, np.ndarray) else array_api_compat.array_namespace(x)


_DEVICE_CONSTANTS: Dict[tuple, torch.Tensor] = {}  # each constant copied to a device once, not at every step


def constant_like(x: Array, c) -> Array:
    """The numpy constant c as an array of x's kind, dtype and device (c itself when x is a float64 array)."""
    if isinstance(x, np.ndarray):
        return np.asarray(c, dtype=x.dtype)
    value = np.asarray(c)
    key = (value.tobytes(), value.shape, value.dtype.str, x.dtype, x.device)
    if key not in _DEVICE_CONSTANTS:
        _DEVICE_CONSTANTS[key] = torch.as_tensor(value, dtype=x.dtype, device=x.device)
    return _DEVICE_CONSTANTS[key]


def zeros_like(x: Array, shape) -> Array:
    """Zeros of x's kind, dtype and device."""
    return namespace(x).zeros(shape, dtype=x.dtype, device=array_api_compat.device(x))


def einsum(spec: str, *operands: Array) -> Array:
    # the array API has no einsum; numpy's keeps the C backend's numbers bit-identical to the committed records'
    return np.einsum(spec, *operands) if isinstance(operands[0], np.ndarray) else torch.einsum(spec, *operands)


class TorchGenerator:
    """numpy Generator.uniform on a torch.Generator: the warp backend samples autoreset states on its device."""

    def __init__(self, seed: int, device, dtype=torch.float32):
        self.device, self.dtype = torch.device(device), dtype
        self.generator = torch.Generator(self.device).manual_seed(seed)

    def uniform(self, low=0.0, high=1.0, size=None) -> torch.Tensor:
        size = (size,) if isinstance(size, int) else tuple(size)
        u = torch.rand(size, generator=self.generator, device=self.device, dtype=self.dtype)
        return low + (high - low) * u


class PhysState(NamedTuple):
    qpos: Array  # (N, nq)
    qvel: Array  # (N, nv)
    sensor: Array  # (N, nsensordata)
    goal: Array  # (N, goal_dim), zero columns for tasks without targets
    ctrl: Optional[Array] = None  # (N, nu) control applied in the step just taken, clipped to ctrlrange


# Rotations, batched, in MuJoCo's conventions
def quat_to_matrix(quat: Array) -> Array:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) in MuJoCo's (w, x, y, z) order (body to world)."""
    xp, (w, x, y, z) = namespace(quat), (quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3])
    return xp.stack(
        [
            xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
            xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
            xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=1,
    )


def matrix_to_quat(rot: Array) -> Array:
    """Unit quaternions (N, 4), (w, x, y, z) with w >= 0, of rotation matrices (N, 3, 3): mujoco's mju_mat2Quat
    (Shepperd's method: the branch of the largest component, then normalized), batched; bit-identical to it on
    float64 (tests/test_tasks.py)."""
    xp, m = namespace(rot), [rot[:, i // 3, i % 3] for i in range(9)]
    branches = [  # (is this the branch, (w, x, y, z)) in mju_mat2Quat's order
        (m[0] + m[4] + m[8] > 0, (0, 1 + m[0] + m[4] + m[8], m[7] - m[5], m[2] - m[6], m[3] - m[1])),
        ((m[0] > m[4]) & (m[0] > m[8]), (1, 1 + m[0] - m[4] - m[8], m[7] - m[5], m[1] + m[3], m[2] + m[6])),
        (m[4] > m[8], (2, 1 - m[0] + m[4] - m[8], m[2] - m[6], m[1] + m[3], m[5] + m[7])),
        (True, (3, 1 - m[0] - m[4] + m[8], m[3] - m[1], m[2] + m[6], m[5] + m[7])),
    ]
    quat, taken = (
        zeros_like(rot, (rot.shape[0], 4)),
        xp.zeros(rot.shape[0], dtype=xp.bool, device=array_api_compat.device(rot)),
    )
    for condition, (k, radicand, *others) in branches:
        use = ~taken & condition
        q_k = 0.5 * xp.sqrt(xp.clip(radicand, 0.0, None))
        safe = xp.where(use, q_k, constant_like(q_k, 1.0))
        parts = [0.25 * other / safe for other in others]
        parts.insert(k, q_k)
        quat = xp.where(use[:, None], xp.stack(parts, axis=1), quat)
        taken = taken | use
    norm = xp.sqrt(xp.sum(quat * quat, axis=1, keepdims=True))  # mju_normalize4: only when |norm - 1| > mjMINVAL
    quat = xp.where(xp.abs(norm - 1) > 1e-15, quat * (1 / norm), quat)
    return quat * xp.where(quat[:, :1] < 0, constant_like(quat, -1.0), constant_like(quat, 1.0))


def to_numpy(x) -> np.ndarray:
    """A numpy array of an env output: itself (C backend) or the tensor copied to the host (warp backend)."""
    return x.cpu().numpy() if isinstance(x, torch.Tensor) else x
