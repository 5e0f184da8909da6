"""The MuJoCo Warp backend (ppo_stabilize_warp.py, `--sim warp`) against the C backend, on Warp's CPU device:
buffer sizes against each model's worst case, per-step (teacher-forced) and free-running parity of observations,
r0, e_v and success, no overflow over a falling humanoid, the selection bank and reset states, snapshots that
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

import contextlib
import gc
import inspect
import json
import os
import re
import subprocess
import sys
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp")
from tiny import tiny_run_flags

import ppo_stabilize as ps
import ppo_stabilize_warp as pw
from benchmarks import warp_parity
from stabilize_utils import ASSETS
from stabilize_utils.arrays import TorchGenerator

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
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
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, ps.TASKS[name].xml))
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
    # the bounds are warp_parity.TOLERANCES (and HUMANOID_TOLERANCES), which gpu_check.sh asserts on a GPU
    errors = warp_parity.one_step_errors(*env_pair(name), steps=100)
    assert warp_parity.failures(dict(task=name, num_envs=N, steps=100, **errors)) == [], (name, errors)
    for key in ("one_step_state_q95", "one_step_r0"):  # each figure is checked (HUMANOID_TOLERANCES too)
        assert key in (warp_parity.HUMANOID_TOLERANCES if name == "humanoid" else warp_parity.TOLERANCES)


@pytest.mark.parametrize("name", PARITY)
def test_free_running_parity_over_a_short_horizon(name):
    steps = warp_parity.FREE_STEPS.get(name, 100)
    errors = warp_parity.free_running_errors(*env_pair(name), steps=steps)
    assert warp_parity.failures(dict(task=name, num_envs=N, steps=steps, **errors)) == [], (name, errors)


def test_parity_bounds_flag_what_exceeds_them():
    rec = dict(task="cartpole", num_envs=8, steps=100, one_step_state=2e-3, one_step_r0=1e-5)
    rec.update(one_step_success_flips=3, one_step_terminated_flips=0)
    assert warp_parity.failures(rec) == ["one_step_state 0.002 > 0.001", "one_step_success_flips 3 > 2"]
    humanoid = dict(task="humanoid", num_envs=8, steps=100, one_step_state=0.5, overflowed=1, diverged=0)
    assert warp_parity.failures(humanoid) == ["humanoid overflowed 1 / diverged 0 world-steps (must be 0)"]
    diverged = dict(task="franka", num_envs=8, steps=100, free_state=float("nan"))
    assert warp_parity.failures(diverged) == ["free_state nan > 0.001"]  # NaN is not within a bound
    line = warp_parity.strict_json(diverged)  # strict JSON: null, and null fails too
    assert warp_parity.failures(json.loads(line)) == ["free_state null"]


def test_the_warp_run_repeats_bit_for_bit_on_the_cpu_device():
    figures = warp_parity.run_to_run(env_pair("quadcopter")[1], steps=20)
    assert figures == dict(run_to_run_state=0.0, run_to_run_identical=True)


def test_humanoid_never_overflows_while_falling():
    counts = warp_parity.overflow_count(env_pair("humanoid")[1], steps=200)
    assert counts["overflowed"] == 0 and counts["diverged"] == 0, counts
    assert counts["falls"] > 0  # random actions make it fall: contacts of every body part were made and reset
    # the buffer use MuJoCo Warp's counters saw, within the sizes (gpu_check.sh records it at 4096 worlds)
    assert (counts["nconmax"], counts["njmax"]) == pw.WARP_SIZES["humanoid"]
    assert 0 < counts["max_contacts_per_world"] <= counts["nconmax"], counts
    assert 0 < counts["max_nefc_per_world"] <= counts["njmax"], counts
    assert counts["max_contacts_per_world"] <= counts["max_contacts_all_worlds"] <= counts["naconmax"], counts


@pytest.mark.parametrize("name", ["pendubot", "franka", "humanoid"])
def test_bank_and_seeded_reset_are_the_c_backends_states(name):
    c_env, w_env = env_pair(name)
    bank = ps.start_bank(c_env.task, N)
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
    source += inspect.getsource(pw.WarpVecEnv._post_physics_eager)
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
    import test_throughput
    import tyro

    out = tmp_path / "t.jsonl"
    argv = ["--task", "pendubot", "--sim", "warp", "--device", "cpu", *test_throughput.TINY, "--out", str(out)]
    test_throughput.throughput.main(
        tyro.cli(test_throughput.throughput.Args, args=argv + ["--repeats", "1", "--threads", "1"])
    )
    (rec,) = [json.loads(line, parse_constant=test_throughput.no_constant) for line in out.read_text().splitlines()]
    test_throughput.check_record(rec, "pendubot", repeats=1)
    assert rec["sim"] == "warp" and rec["mujoco_warp"] == "4.0.0" and rec["preset"] == "cpu"
    assert rec["cuda_graph"] is False and rec["mj_step_us"] > 0  # CPU figures kept on the CPU device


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
    resets = TorchGenerator(pw.device_seed(0), "cpu").uniform(0.0, 1.0, 5)
    assert not torch.equal(noise, resets) and pw.device_seed(0) == pw.device_seed(0) != pw.device_seed(1)


# --- the device check: one line naming what is missing, exit status 2, nothing written ---
@pytest.fixture
def cuda_node(monkeypatch):
    """This CPU machine dressed up, piece by piece, as a CUDA node (the pieces a test then takes away)."""
    import warp

    pw.import_warp(torch.device("cpu"))
    monkeypatch.setattr(torch.version, "cuda", "13.0")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(warp, "get_cuda_toolkit_version", lambda: (13, 4))
    monkeypatch.setattr(warp, "get_cuda_driver_version", lambda: (13, 0))
    monkeypatch.setattr(warp, "get_cuda_device_count", lambda: 1)
    return warp


def test_warp_lang_needs_a_driver_of_its_toolkits_major_version():
    # the rule check_device states is Warp's own (warp/_src/context.py, minor-version compatibility), and this
    # warp-lang is built with CUDA 13 (drivers R580 and newer)
    import warp

    pw.import_warp(torch.device("cpu"))
    toolkit = warp.get_cuda_toolkit_version()
    assert warp.config.version == "1.20.1" and toolkit[0] == 13 and pw.DRIVER_BRANCH[13] == "R580"
    runtime = warp._src.context.runtime
    if runtime.is_cuda_compatibility_enabled:
        assert runtime.min_driver_version == (toolkit[0], 0)


@pytest.mark.parametrize(
    "missing, message",
    [
        ("torch", "--device cuda: this torch (2.13.0+cpu) is built without CUDA; install torch's CUDA build"),
        ("driver", "--device cuda: no CUDA driver found (or it failed to initialize); warp-lang 1.20.1 is built"),
        ("old_driver", "--device cuda: the CUDA driver is 12.8, too old: warp-lang 1.20.1 is built with CUDA Toolkit"),
        ("device", "--device cuda: no CUDA device (CUDA driver 13.0); use --device cpu"),
        ("torch_driver", "--device cuda: torch 2.13.0+cpu (CUDA 13.0) cannot use this machine's CUDA driver 13.0"),
    ],
)
def test_a_node_without_a_usable_gpu_is_one_line_exit_2(missing, message, cuda_node, monkeypatch, tmp_path, capsys):
    if missing == "torch":
        monkeypatch.setattr(torch.version, "cuda", None)
    elif missing in ("driver", "old_driver"):
        monkeypatch.setattr(cuda_node, "get_cuda_driver_version", lambda: None if missing == "driver" else (12, 8))
    elif missing == "device":
        monkeypatch.setattr(cuda_node, "get_cuda_device_count", lambda: 0)
    else:
        monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch, "__version__", "2.13.0+cpu")
    runs = tmp_path / "runs"
    assert ps.main([*TINY, "--sim", "warp", "--device", "cuda", "--runs-dir", str(runs)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: " + message) and len(err.strip().splitlines()) == 1, err
    if missing in ("driver", "old_driver"):
        assert "needs a CUDA 13.0 driver or newer (R580 or newer)" in err
    assert not runs.exists()
    with pytest.raises(ps.ConfigError, match="^--device cuda"):  # the env checks too: no RuntimeError from Warp
        pw.WarpVecEnv(ps.TASKS["cartpole"], 2, device="cuda")


def test_gpu_check_without_a_gpu_writes_the_device_block_and_the_reason(tmp_path):
    if torch.version.cuda is not None:
        pytest.skip("torch's CUDA build: this is the no-GPU path of a CPU-only torch")
    out = tmp_path / "gpu_check.json"
    python = dict(os.environ, PYTHON=sys.executable)  # the interpreter running the tests, venv activated or not
    done = subprocess.run(
        ["bash", "benchmarks/gpu_check.sh", "cuda", str(out)], cwd=ROOT, capture_output=True, text=True, env=python
    )
    assert done.returncode == 2, done.stderr
    assert f"no usable device; wrote {out}" in done.stderr
    result = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))
    assert result["device"]["torch"] == torch.__version__ and result["device"]["mujoco_warp"] == "4.0.0"
    assert result["reason"].startswith("--device cuda: this torch") and result["steps"]["device"]["rc"] != 0
    assert result["parity"] == [] and result["failures"] == ["step device: exit status 1"]


def test_gpu_check_says_when_it_could_not_write_its_json(tmp_path):
    # an interpreter without the project's packages: every step fails, the merge too; no "wrote" for a missing file
    bare = tmp_path / "python"
    bare.write_text("#!/bin/sh\nexit 1\n")
    bare.chmod(0o755)
    out = tmp_path / "gpu_check.json"
    done = subprocess.run(
        ["bash", "benchmarks/gpu_check.sh", "cuda", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHON=str(bare)),
    )
    assert done.returncode == 2 and not out.exists()
    assert f"could not write {out}" in done.stderr and "wrote" not in done.stderr.replace("could not write", "")


@pytest.mark.slow  # a few minutes of Warp's CPU device: every step of gpu_check.sh at toy sizes
def test_gpu_check_runs_every_step_on_the_cpu_device(tmp_path):
    out = tmp_path / "gpu_check.json"
    sizes = dict(GPU_CHECK_WORLDS="4", GPU_CHECK_PARITY_WORLDS="4", GPU_CHECK_TASKS="cartpole")
    sizes.update(GPU_CHECK_OVERFLOW_STEPS="20", GPU_CHECK_THROUGHPUT_STEPS="5", GPU_CHECK_TRAIN_NUM_STEPS="8")
    sizes.update(GPU_CHECK_PRESET="cpu", GPU_CHECK_COMPILE_TASKS="cartpole")
    done = subprocess.run(
        ["bash", "benchmarks/gpu_check.sh", "cpu", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, **sizes, "PYTHON": sys.executable},
    )
    result = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))
    assert done.returncode == 0 and result["failures"] == [], (done.stderr, result["failures"])
    assert all(step["rc"] == 0 for step in result["steps"].values())
    assert [r["task"] for r in result["parity"]] == ["cartpole"] == [r["task"] for r in result["parity_repeat"]]
    assert result["parity_run_to_run"]["cartpole"]["identical"]  # the CPU device repeats itself
    assert all(r["run_to_run_identical"] for r in result["parity_deterministic"])
    (humanoid,) = result["humanoid_buffers"]
    assert humanoid["overflow_worlds"] == 4 and 0 < humanoid["max_nefc_per_world"] <= humanoid["njmax"]
    (speed,) = result["throughput"]
    assert speed["task"] == "cartpole" and speed["sim"] == "warp" and speed["preset"] == "cpu"
    assert speed["compile"] and speed["train_compiled_sps"] > 0  # --compile timed beside eager


# --- CUDA-graph capture: the garbage collector off during it, and no graph without Warp's memory pool ---
class FakeWarp:
    """The part of warp that capture_graph uses, on a machine without a GPU."""

    def __init__(self, mempool: bool):
        self.mempool, self.launched = mempool, []

    def is_mempool_enabled(self, device):
        return self.mempool

    def ScopedDevice(self, device):
        return contextlib.nullcontext()

    def ScopedCapture(self, device):
        return contextlib.nullcontext(SimpleNamespace(graph="graph"))


def test_capture_suspends_garbage_collection_and_falls_back_without_a_mempool(capsys):
    seen = []
    assert pw.capture_graph(FakeWarp(mempool=True), "cuda:0", lambda: seen.append(gc.isenabled())) == "graph"
    assert seen == [False] and gc.isenabled() and capsys.readouterr().out == ""

    def fails():
        raise RuntimeError("capture failed")

    with pytest.raises(RuntimeError):
        pw.capture_graph(FakeWarp(mempool=True), "cuda:0", fails)
    assert gc.isenabled()  # re-enabled on the way out
    assert pw.capture_graph(FakeWarp(mempool=False), "cuda:0", lambda: seen.append("ran")) is None
    out = capsys.readouterr().out
    assert seen == [False] and len(out.strip().splitlines()) == 1 and "without a CUDA graph" in out


# --- the warp-only flags: MuJoCo Warp's deterministic mode and the compiled post-physics step ---
def test_warp_only_flags_are_absent_from_the_config_unless_set(tmp_path, capsys):
    default = ps.resolve_config(ps.Args(task="cartpole", sim="warp"))
    assert "deterministic" not in default and "compile_env" not in default
    assert "deterministic" not in ps.resolve_config(ps.Args(task="cartpole"))
    cfg = ps.resolve_config(ps.Args(task="cartpole", sim="warp", deterministic=True, compile_env=True))
    assert cfg["deterministic"] is True and cfg["compile_env"] is True
    assert ps.default_run_name(cfg) != ps.default_run_name(default)
    assert ps.Config.from_json(json.loads(json.dumps(dict(cfg)))).deterministic is True  # config.json loads back
    runs = tmp_path / "runs"
    assert ps.main([*TINY, "--deterministic", "True", "--runs-dir", str(runs)]) == 2
    err = capsys.readouterr().err
    assert err == "error: --deterministic and --compile-env are for --sim warp (the C backend is deterministic)\n"
    assert not runs.exists()
    # --compile on warp compiles the env's post-physics step too, as --compile-env does
    compiled = ps.env_for(ps.resolve_config(ps.Args(task="cartpole", sim="warp", compile=True)), 2, device="cpu")
    eager = ps.env_for(default, 2, device="cpu")
    assert compiled._post_physics is not None and eager._post_physics is None


def trajectory(env, steps=30, seed=0):
    """obs, reward, terminated, truncated, r0 and final_obs of `steps` random-action steps from reset(seed), half
    of the worlds timing out at the 5th step (autoresets drawn on the device)."""
    env.reset(seed=seed)
    env.episode_step[::2] = env.task.episode_steps - 5
    out = []
    for action in warp_parity.random_actions(seed, steps, env.num_envs, env.model.nu):
        obs, reward, terminated, truncated, info = env.step(torch.as_tensor(action))
        out.append([x.clone() for x in (obs, reward, terminated, truncated, info["r0"], info["final_obs"])])
    assert any(step[3].any() for step in out)  # the reset branch ran
    return out


@pytest.mark.parametrize("name", ["quadcopter", pytest.param("humanoid", marks=pytest.mark.slow)])
def test_deterministic_mode_on_the_cpu_device(name):
    import mujoco_warp as mjw

    env = pw.WarpVecEnv(ps.TASKS[name], N, deterministic=True)
    assert env.warp_model.opt.deterministic == int(mjw.DeterminismType.ALL)
    assert env_pair(name)[1].warp_model.opt.deterministic == 0
    # sorted contacts and canonical rows: the same physics to float32 rounding, and a run repeats bit for bit
    for got, expected in zip(trajectory(env), trajectory(env_pair(name)[1])):
        for a, b in zip(got, expected):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
    assert warp_parity.run_to_run(env, steps=10)["run_to_run_identical"]


@pytest.mark.parametrize("name", ["cartpole", pytest.param("humanoid", marks=pytest.mark.slow)])
def test_compiled_post_physics_step_matches_the_eager_one(name):
    # torch.compile of observation, reward, success and autoresets (--compile-env): same numbers to float32 rounding
    eager, compiled = (
        pw.WarpVecEnv(ps.TASKS[name], N, seed=3),
        pw.WarpVecEnv(ps.TASKS[name], N, seed=3, compile_env=True),
    )
    assert compiled._post_physics is not None and eager._post_physics is None
    for got, expected in zip(trajectory(compiled, seed=4), trajectory(eager, seed=4)):
        for a, b in zip(got, expected):
            torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)
    assert compiled.diverged_total == eager.diverged_total


def test_step_ops_benchmark_counts_the_torch_work_of_a_step(tmp_path, capsys):
    # benchmarks/step_ops.py: the quadcopter's post-physics work, counted, with views told apart
    from benchmarks import step_ops

    out = tmp_path / "ops.jsonl"
    step_ops.main(step_ops.Args(task="quadcopter", num_envs=4, steps=2, warmup=1, out=str(out)))
    rec = json.loads(out.read_text())
    assert rec["task"] == "quadcopter" and 100 < rec["computing_ops_per_step"] < rec["ops_per_step"] < 1000
    assert rec["by_op"]["aten.where"] >= 1 and "torch ops per step" in capsys.readouterr().out
