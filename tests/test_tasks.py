"""The task table's formulas are written once for numpy and torch (the array API): on float64 tensors
every observation, reward term, predicate and initial-state sampler equals the numpy one to rounding, on float32 to
float32 precision; matrix_to_quat is mujoco's mju_mat2Quat bit for bit."""

import hashlib
import json
import os
import sys

import mujoco
import numpy as np
import pytest
import torch
from numerics import numerics_signature

import ppo_stabilize as ps
from stabilize_utils.arrays import PhysState, TorchGenerator, matrix_to_quat, quat_to_matrix

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROWS = dict(ps.TASKS, franka_partial=ps.FRANKA_TARGETS["partial"])


def random_rotations(rng, n):
    quat = rng.normal(size=(n, 4))
    return quat_to_matrix(quat / np.linalg.norm(quat, axis=1, keepdims=True))


def test_matrix_to_quat_is_mujocos_mat2quat_bit_for_bit():
    rng = np.random.default_rng(0)
    # random rotations hit all four branches of Shepperd's method; the diagonal ones sit on the branch edges
    edges = np.array([np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
    rot = np.concatenate([random_rotations(rng, 4000), edges])
    expected = np.empty((len(rot), 4))
    for i, r in enumerate(rot):
        mujoco.mju_mat2Quat(expected[i], r.ravel())
    expected *= np.where(expected[:, :1] < 0, -1.0, 1.0)
    assert np.array_equal(matrix_to_quat(rot), expected)
    assert np.allclose(quat_to_matrix(matrix_to_quat(rot)), rot, atol=1e-12)
    # the same function on torch
    on_torch = matrix_to_quat(torch.as_tensor(rot)).numpy()
    assert np.allclose(on_torch, expected, atol=1e-15, rtol=0)


def states(name, n, rng):
    """Physics states around the task's starts, spread out so that every branch of its formulas is taken."""
    task = ROWS[name]
    qpos, qvel, goal = task.sample_initial(rng, n)
    qpos = qpos + rng.normal(scale=0.5, size=qpos.shape)
    qvel = qvel + rng.normal(scale=1.0, size=qvel.shape)
    if name in ("quadcopter", "humanoid"):  # unit quaternions
        qpos[:, 3:7] /= np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
    if name == "humanoid":
        qpos[: n // 2, 2] = rng.uniform(0.6, 1.4, n // 2)  # some fallen
        goal[: n // 4] = qpos[: n // 4, :2] + rng.normal(scale=0.3, size=(n // 4, 2))  # some in the braking zone
    nu = {"quadcopter": 4, "franka": 7, "franka_partial": 7, "humanoid": 21}.get(name, 1)
    ctrl = rng.uniform(-1, 1, (n, nu))
    return PhysState(qpos, qvel, np.zeros((n, 0)), goal, ctrl)


def on_torch(state, dtype):
    return PhysState(*(torch.as_tensor(x, dtype=dtype) for x in state))


def outputs(task, s):
    """Everything the environment computes from a state, as a dict of arrays."""
    r0, e_v = task.reward_terms(s)
    out = dict(obs=task.observe(s, True), obs_nv=task.observe(s, False), r0=r0, e_v=e_v, success=task.success(s))
    out.update(task.step_outcome(s)[3] or {})
    if task.terminated is not None:
        out["terminated"] = task.terminated(s)
    return out


@pytest.mark.parametrize("name", list(ROWS))
def test_task_formulas_agree_on_numpy_and_torch(name):
    task, rng = ROWS[name], np.random.default_rng(1)
    s = states(name, 256, rng)
    expected = outputs(task, s)
    got64 = outputs(task, on_torch(s, torch.float64))
    got32 = outputs(task, on_torch(s, torch.float32))
    for key, value in expected.items():
        assert isinstance(got64[key], torch.Tensor) and got64[key].shape == value.shape, key
        if value.dtype == bool:
            assert got64[key].dtype == torch.bool and np.array_equal(got64[key].numpy(), value), key
            # float32 may flip a predicate only for states within rounding of a threshold
            assert (got32[key].numpy() != value).mean() < 0.02, key
        else:
            assert got64[key].dtype == torch.float64 and got32[key].dtype == torch.float32, key
            np.testing.assert_allclose(got64[key].numpy(), value, rtol=1e-12, atol=1e-12, err_msg=key)
            np.testing.assert_allclose(got32[key].numpy(), value, rtol=1e-4, atol=1e-4, err_msg=key)


def test_torch_generator_is_seeded_uniform_on_its_device():
    a, b = TorchGenerator(3, "cpu"), TorchGenerator(3, "cpu")
    x, y = a.uniform(-2.0, 5.0, (1000, 3)), b.uniform(-2.0, 5.0, (1000, 3))
    assert torch.equal(x, y) and x.dtype == torch.float32 and x.shape == (1000, 3)
    assert x.min() >= -2.0 and x.max() < 5.0 and abs(x.mean().item() - 1.5) < 0.2
    assert a.uniform(0.0, 1.0, 7).shape == (7,)
    assert not torch.equal(a.uniform(size=5), TorchGenerator(4, "cpu").uniform(size=5))


@pytest.mark.parametrize("name", list(ROWS))
def test_initial_states_on_torch_have_the_numpy_shapes_and_distribution(name):
    task, n = ROWS[name], 2000
    expected = task.sample_initial(np.random.default_rng(0), n)
    got = task.sample_initial(TorchGenerator(0, "cpu", torch.float64), n)
    for e, g in zip(expected, got):
        assert isinstance(g, torch.Tensor) and g.dtype == torch.float64 and tuple(g.shape) == e.shape
        if e.size:  # the same distribution: equal ranges and means within sampling error
            g = g.numpy()
            assert np.allclose(g.min(0), e.min(0), atol=0.1) and np.allclose(g.max(0), e.max(0), atol=0.1)
            assert np.allclose(g.mean(0), e.mean(0), atol=0.05)
    if name == "franka":  # the target quaternion is the hand pose of the target posture
        q_target, quat = got[2][:, :7], got[2][:, 10:14]
        assert torch.allclose(quat_to_matrix(quat), ps.panda_hand_pose(q_target)[1], atol=1e-12)


DIGESTS = os.path.join(ROOT, "tests", "fixtures", "task_outputs_sha256.json")


def output_digests():
    """sha256 per task of its initial states and of everything it computes on fixed numpy states."""
    digests = {}
    for name, task in ROWS.items():
        h = hashlib.sha256()
        for array in task.sample_initial(np.random.default_rng(5), 64):
            h.update(np.ascontiguousarray(array).tobytes())
        for key, value in sorted(outputs(task, states(name, 64, np.random.default_rng(2))).items()):
            h.update(key.encode() + np.ascontiguousarray(value).tobytes())
        digests[name] = h.hexdigest()
    return digests


def test_numpy_formulas_are_bit_identical_to_the_recorded_release():
    # the numpy path computes exactly what the committed results were computed with. The digests were written by the
    # code before the formulas moved to the array API (its revision REF: CHANGELOG.md, "Reference code of the
    # fixtures"), one record per machine numerics (tests/numerics.py): the original record on its own machine, then
    # on others with
    #   mkdir /tmp/ref && git archive REF | tar -x -C /tmp/ref && python tests/test_tasks.py --record /tmp/ref
    with open(DIGESTS) as f:
        recorded = json.load(f)
    got, signature = output_digests(), numerics_signature()
    if signature in recorded:
        assert got == recorded[signature], signature
    elif got not in recorded.values():
        pytest.skip(f"no digests recorded for this machine's numerics ({signature}); record them (see the comment)")


if __name__ == "__main__":
    # --record REFERENCE_ROOT: this machine's digests of the ppo_stabilize.py in REFERENCE_ROOT (the reference code)
    if len(sys.argv) != 3 or sys.argv[1] != "--record":
        sys.exit("usage: python tests/test_tasks.py --record REFERENCE_ROOT   (a folder with the reference code)")
    import importlib.util

    spec = importlib.util.spec_from_file_location("reference", os.path.join(sys.argv[2], "ppo_stabilize.py"))
    ps = importlib.util.module_from_spec(spec)  # the module-level names that outputs and states look up
    spec.loader.exec_module(ps)
    ROWS = dict(ps.TASKS, franka_partial=ps.FRANKA_TARGETS["partial"])
    with open(DIGESTS) as f:
        recorded = json.load(f)
    recorded[numerics_signature()] = output_digests()
    with open(DIGESTS, "w") as f:
        json.dump(recorded, f, indent=1)
        f.write("\n")
    print(f"recorded {numerics_signature()!r} in {DIGESTS}")
