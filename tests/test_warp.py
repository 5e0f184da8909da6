"""The MuJoCo Warp backend (ppo_stabilize_warp.py, `--sim warp`) against the C backend, on Warp's CPU device:
buffer sizes against each model's worst case, per-step (teacher-forced) and free-running parity of observations,
r0, e_v and success, no overflow over a falling humanoid, the evaluation bank and reset states, snapshots that
resume on either backend, one PPO iteration per task end to end, and the bad-input errors. The parity figures
are benchmarks/warp_parity.py's (the same figures that benchmarks/gpu_check.sh records on a GPU).

Parity tolerances, relative to 1 + |value| (the figures these tests see are committed in
results/warp/parity_cpu.jsonl, from `python benchmarks/warp_parity.py --num-envs 8 --overflow-steps 600 --out ...`):
float32 has eps 1.2e-7, and one control step is at most 4 substeps of a solver whose tolerance MuJoCo Warp raises to
1e-6. Per step, 95 % of world-steps must agree to 1e-5 (seen: 6e-8 to 1.3e-6) and every one to 1e-3 (seen: 1e-6 on
the planar tasks, 1.4e-5 franka, 8e-5 at the quadcopter's floor impacts); r0 and e_v to 1e-4 (seen: 1.8e-6). The
falling humanoid has contact events (a state within rounding of a contact's activation makes a contact in one
backend only: O(1) velocity differences in about 3 % of world-steps), so it is held to its 95 % quantile. Free
running, 1e-3 (seen: 6e-5 at most): the planar swing-ups are chaotic, so their horizon is 30 steps, the quadcopter's
20 (random thrust crashes it), the humanoid's 10; franka runs 100. Every Warp model compiles once per machine
(Warp's kernel cache, ~/.cache/warp) and loads once per process."""

import inspect
import json
import os
import re
import sys

import mujoco
import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from tiny import tiny_run_flags  # noqa: E402

import ppo_stabilize as ps  # noqa: E402
import ppo_stabilize_warp as pw  # noqa: E402

sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
import warp_parity  # noqa: E402

PARITY = ["cartpole", "pendubot", "quadcopter", "franka", "humanoid"]
N = 8
_ENVS = {}


def env_pair(name, n=N):
    """The C and the warp env of task `name` (cached per process: Warp loads each model's kernels once)."""
    if (name, n) not in _ENVS:
        _ENVS[name, n] = warp_parity.env_pair(name, n)
    return _ENVS[name, n]


def contact_pairs(model):
    """Geom pairs that MuJoCo's filter lets collide (contype/conaffinity, not within a body or parent-child)."""
    pairs = []
    for a in range(model.ngeom):
        for b in range(a + 1, model.ngeom):
            ba, bb = model.geom_bodyid[a], model.geom_bodyid[b]
            compatible = (model.geom_contype[a] & model.geom_conaffinity[b]) or (
                model.geom_contype[b] & model.geom_conaffinity[a]
            )
            weld_a, weld_b = model.body_weldid[ba], model.body_weldid[bb]
            parent_child = model.body_weldid[model.body_parentid[weld_a]] == weld_b or (
                model.body_weldid[model.body_parentid[weld_b]] == weld_a
            )
            if compatible and weld_a != weld_b and not (parent_child and weld_a and weld_b):
                pairs.append((a, b))
    return pairs


@pytest.mark.parametrize("name", list(ps.TASKS))
def test_buffer_sizes_cover_each_models_worst_case(name):
    model = mujoco.MjModel.from_xml_path(os.path.join(ps.ASSETS, ps.TASKS[name].xml))
    g = mujoco.mjtGeom
    # the most contacts MuJoCo (Warp) makes between a plane and each primitive
    per_plane_pair = {
        int(g.mjGEOM_SPHERE): 1,
        int(g.mjGEOM_CAPSULE): 2,
        int(g.mjGEOM_BOX): 4,
        int(g.mjGEOM_ELLIPSOID): 1,
    }
    contacts = rows = 0
    for a, b in contact_pairs(model):
        types = {int(model.geom_type[a]), int(model.geom_type[b])}
        assert int(g.mjGEOM_PLANE) in types, (
            f"{name}: geoms {a} and {b} can collide; only floor contacts are bounded here"
        )
        other = b if model.geom_type[a] == g.mjGEOM_PLANE else a
        k = per_plane_pair[int(model.geom_type[other])]
        condim = max(model.geom_condim[a], model.geom_condim[b])
        contacts += k
        rows += k * (1 if condim == 1 else 2 * (condim - 1))  # pyramidal friction cones
    rows += int(model.jnt_limited.sum())  # one row per limited joint at its limit
    nconmax, njmax = pw.WARP_SIZES[name]
    assert contacts <= nconmax and rows <= njmax, (name, contacts, rows)


@pytest.mark.parametrize("name", PARITY)
def test_one_step_parity_from_the_same_states(name):
    errors = warp_parity.one_step_errors(*env_pair(name), steps=100)
    if name == "humanoid":  # a falling humanoid's impacts: a few contact events per world (benchmarks/warp_parity.py)
        assert errors["one_step_state_q95"] < 1e-4 and errors["one_step_state_above_1e-4"] < 0.05, errors
        assert errors["one_step_r0"] < 1e-2, errors
    else:
        assert errors["one_step_state"] < 1e-3 and errors["one_step_obs"] < 1e-3, (name, errors)
        assert errors["one_step_state_q95"] < 1e-5, (name, errors)
        assert errors["one_step_r0"] < 1e-4 and errors["one_step_e_v"] < 1e-4, (name, errors)
    assert errors["one_step_terminated_flips"] == 0, errors
    assert errors["one_step_success_flips"] <= 2, errors  # only states within rounding of a threshold may flip


@pytest.mark.parametrize("name", PARITY)
def test_free_running_parity_over_a_short_horizon(name):
    steps = warp_parity.FREE_STEPS.get(name, 100)
    errors = warp_parity.free_running_errors(*env_pair(name), steps=steps)
    assert errors["free_state"] < 1e-3 and errors["free_r0"] < 1e-3, (name, errors)


def test_humanoid_never_overflows_while_falling():
    counts = warp_parity.overflow_count(env_pair("humanoid")[1], steps=200)
    assert counts["overflowed"] == 0 and counts["diverged"] == 0, counts
    assert counts["falls"] > 0  # random actions make it fall: contacts of every body part were made and reset


@pytest.mark.parametrize("name", ["pendubot", "franka", "humanoid"])
def test_bank_and_seeded_reset_are_the_c_backends_states(name):
    c_env, w_env = env_pair(name)
    bank = ps.eval_bank(c_env.task, N)
    w_env.reset_to(*bank)
    assert np.array_equal(w_env.qpos.numpy(), bank[0].astype(np.float32))
    assert np.array_equal(w_env.goal.numpy(), bank[2].astype(np.float32))
    c_obs, _ = c_env.reset(seed=7)
    w_obs, _ = w_env.reset(seed=7)
    nq = c_env.model.nq
    assert np.array_equal(w_env.qpos.numpy(), c_env.state[:, 1 : 1 + nq].astype(np.float32))
    np.testing.assert_allclose(w_obs.numpy(), c_obs, rtol=1e-6, atol=1e-6)


def test_autoresets_draw_on_the_device_and_time_outs_restart():
    _, w_env = env_pair("cartpole")
    w_env.reset(seed=1)
    w_env.episode_step.fill_(w_env.task.episode_steps - 1)  # every env times out at the next step
    w_env.episode_step[0] = 0
    obs, _, _, truncated, info = w_env.step(torch.zeros(N, 1))
    assert truncated[1:].all() and not truncated[0]
    assert torch.equal(info["_final_obs"], truncated)
    assert (w_env.episode_step[1:] == 0).all() and w_env.episode_step[0] == 1
    assert torch.allclose(obs, w_env.observe())
    # the new episodes hang down (theta ~ pi +- 0.2) from the device stream
    assert ((w_env.qpos[1:, 1] - np.pi).abs() <= 0.2 + 1e-6).all()


def test_step_path_has_no_host_sync():
    source = inspect.getsource(pw.WarpVecEnv.step) + inspect.getsource(pw.WarpVecEnv.step_physics)
    source += inspect.getsource(pw.WarpVecEnv._reset_where) + inspect.getsource(pw.WarpVecEnv._physics_body)
    assert not re.search(r"\.(numpy|cpu|item|tolist)\(|\bbool\(|\bint\(|\bfloat\(|\.any\(\)\s*:", source)


TINY = tiny_run_flags(num_envs=4, num_steps=8, iterations=1)


# CI runs three of the tasks end to end (Euler without contacts, floor contacts, implicitfast with terminations);
# the others, every one with a 600-step evaluation on Warp's slow CPU device, are marked slow: `-m slow` runs them
CI_TASKS = ("cartpole", "quadcopter", "humanoid")


@pytest.mark.parametrize("name", [t if t in CI_TASKS else pytest.param(t, marks=pytest.mark.slow) for t in ps.TASKS])
def test_one_ppo_run_per_task_on_warp_writes_a_normal_run_folder(name, tmp_path):
    flags = [*TINY, "--task", name, "--sim", "warp", "--runs-dir", str(tmp_path), "--run-name", "w"]
    assert ps.main(flags) == 0
    run = tmp_path / "w"
    for path in ("config.json", "metrics.csv", "eval.jsonl", "summary.json", "checkpoints/model_0.pt"):
        assert (run / path).exists(), path
    summary = json.loads((run / "summary.json").read_text())
    assert summary["sim"] == "warp" and json.loads((run / "config.json").read_text())["sim"] == "warp"
    assert len((run / "metrics.csv").read_text().splitlines()) == 2


def test_checkpoints_resume_on_the_other_backend(tmp_path):
    base = [*TINY, "--task", "pendubot", "--runs-dir", str(tmp_path)]
    assert ps.main([*base, "--run-name", "c"]) == 0
    ckpt = torch.load(tmp_path / "c" / "checkpoints" / "model_0.pt", weights_only=False)
    _, w_env = env_pair("pendubot", n=4)
    w_env.restore(ckpt["env"])
    assert np.array_equal(w_env.snapshot()["state"], ckpt["env"]["state"].astype(np.float32).astype(np.float64))
    # C run -> warp, then that warp run -> C
    assert ps.main([*base, "--sim", "warp", "--iterations", "2", "--resume", str(tmp_path / "c")]) == 0
    assert ps.main([*base, "--iterations", "3", "--resume", str(tmp_path / "c")]) == 0
    rows = (tmp_path / "c" / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "1", "2"]


def test_bad_sim_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, monkeypatch):
    runs = tmp_path / "runs"
    with pytest.raises(SystemExit) as exit_info:
        ps.main([*TINY, "--sim", "physx", "--runs-dir", str(runs)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and len(err.strip().splitlines()) == 1
    assert "invalid choice 'physx' for argument '--sim'. Expected one of: mujoco, warp" in err
    # mujoco-warp missing
    monkeypatch.setitem(sys.modules, "mujoco_warp", None)
    assert ps.main([*TINY, "--sim", "warp", "--runs-dir", str(runs)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --sim warp needs mujoco-warp") and len(err.strip().splitlines()) == 1, err
    monkeypatch.undo()

    # a model MuJoCo Warp cannot run
    def refuse(model):
        raise NotImplementedError("Integrator RK4 is not supported")

    monkeypatch.setattr(sys.modules["mujoco_warp"], "put_model", refuse)
    assert ps.main([*TINY, "--sim", "warp", "--runs-dir", str(runs)]) == 2
    err = capsys.readouterr().err
    assert "--sim warp: task cartpole: MuJoCo Warp cannot run its model" in err and len(err.strip().splitlines()) == 1
    assert not runs.exists()


@pytest.mark.slow  # a training with a 600-step evaluation on Warp's CPU device
def test_throughput_benchmark_on_warp_smoke(tmp_path):
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    import test_throughput
    import tyro

    out = tmp_path / "t.jsonl"
    argv = ["--task", "pendubot", "--sim", "warp", "--device", "cpu", *test_throughput.TINY, "--out", str(out)]
    test_throughput.throughput.main(
        tyro.cli(test_throughput.throughput.Args, args=argv + ["--repeats", "1", "--threads", "1"])
    )
    (rec,) = [json.loads(line) for line in out.read_text().splitlines()]
    test_throughput.check_record(rec, "pendubot", repeats=1)
    assert rec["sim"] == "warp" and rec["mujoco_warp"] == "4.0.0"


@pytest.mark.parametrize("bad", [np.nan, 1e30])
def test_divergence_resets_the_world_and_is_counted(bad):
    # as the C backend's test_divergence_resets_env_and_is_counted
    _, env = env_pair("pendubot")
    env.reset(seed=0)
    before = env.diverged_total
    env.qvel[1, 1] = bad
    pre_step_obs = env.observe()[1].clone()
    obs, reward, _, truncated, info = env.step(torch.zeros(N, 1))
    assert info["diverged"].tolist() == [False, True] + [False] * (N - 2)
    assert truncated[1] and not truncated[0] and env.diverged_total == before + 1
    assert torch.isfinite(obs).all() and torch.isfinite(reward).all()
    assert env.episode_step[1] == 0 and abs(env.qpos[1, 0] - np.pi) <= 0.2 + 1e-6  # a fresh start
    if np.isfinite(bad):  # it ends on its last valid (speed-clamped) state
        pre_step_obs[-2:] = pre_step_obs[-2:].clamp(-20.0, 20.0)
        assert torch.allclose(info["final_obs"][1], pre_step_obs)


def test_the_autoreset_stream_is_not_torchs_own():
    # torch draws the action noise and the minibatch order from the training seed; the device-side resets must not
    torch.manual_seed(0)
    noise = torch.rand(5)
    resets = ps.TorchGenerator(pw.device_seed(0), "cpu").uniform(0.0, 1.0, 5)
    assert not torch.equal(noise, resets) and pw.device_seed(0) == pw.device_seed(0) != pw.device_seed(1)
