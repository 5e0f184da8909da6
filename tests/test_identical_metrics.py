"""Speed changes must not change numbers: tiny training runs, same seed and thread count, must log the same
metrics.csv and eval.jsonl as the code before the speed work, column by column except the timing columns, and end
with bit-identical network weights, with one thread and with two (--sim-threads = --torch-threads).

The fixture tests/fixtures/identical_metrics.json was written by the reference code (the code before the speed
work; CHANGELOG.md, "Reference code of the fixtures", names its revision REF), one record per machine numerics
(tests/numerics.py: the same code gives other last bits on another CPU): the first on its own machine (signature not
recorded), others with

    mkdir /tmp/ref && git archive REF | tar -x -C /tmp/ref
    python tests/test_identical_metrics.py --record /tmp/ref

(the reference folder's ppo_stabilize.py runs; the record goes into this checkout's fixture). On a machine whose
numerics have no record the runs are compared to the first record to a tolerance (they differ there in the last
bits, which training carries to about 1e-4 relative), weights not compared. Re-record only for a change that is
meant to alter the numbers, never for a speed change.
"""

import csv
import hashlib
import json
import math
import os
import subprocess
import sys
import warnings

import pytest
from numerics import UNRECORDED, numerics_signature

from stabilize_utils.threads import SMALL_BATCH_ROWS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURE = os.path.join(ROOT, "tests", "fixtures", "identical_metrics.json")
TIMING = {"wall_s", "sps"}  # metrics.csv / eval.jsonl columns that measure time, not learning
RUNS = {
    # the reference run: cartpole, default selection bank
    "cartpole": [
        "--task",
        "cartpole",
        "--num-envs",
        "4",
        "--num-steps",
        "16",
        "--iterations",
        "3",
        "--checkpoint-interval",
        "1",
    ],
    # a goal task (quadcopter) and one with action clipping, terminations and the fall reward (humanoid)
    "quadcopter": [
        "--task",
        "quadcopter",
        "--num-envs",
        "4",
        "--num-steps",
        "16",
        "--iterations",
        "2",
        "--checkpoint-interval",
        "1",
        "--eval-bank-size",
        "4",
    ],
    "humanoid": [
        "--task",
        "humanoid",
        "--num-envs",
        "4",
        "--num-steps",
        "16",
        "--iterations",
        "2",
        "--checkpoint-interval",
        "1",
        "--eval-bank-size",
        "4",
        "--beta",
        "0.5",
        "--velocity-cap",
        "2",
    ],
}
THREADS = (1, 2)  # --sim-threads = --torch-threads
COMMON = ["--no-progress", "--seed", "3"]


def tiny_run(name, threads, runs_dir):
    """Train RUNS[name] in a fresh process; returns its logs without timing columns and a hash of the final weights."""
    run_dir = os.path.join(runs_dir, f"{name}_{threads}")
    proc = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "ppo_stabilize.py"),
            *RUNS[name],
            *COMMON,
            "--sim-threads",
            str(threads),
            "--torch-threads",
            str(threads),
            "--runs-dir",
            runs_dir,
            "--run-name",
            os.path.basename(run_dir),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        metrics = [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(f)]
    with open(os.path.join(run_dir, "eval.jsonl")) as f:
        evals = [{k: v for k, v in json.loads(line).items() if k not in TIMING} for line in f]
    import torch

    last = max(int(f[6:-3]) for f in os.listdir(os.path.join(run_dir, "checkpoints")) if f.startswith("model_"))
    ckpt = torch.load(os.path.join(run_dir, "checkpoints", f"model_{last}.pt"), map_location="cpu", weights_only=False)
    digest = hashlib.sha256()
    for key, tensor in sorted(ckpt["agent"].items()):
        digest.update(key.encode() + tensor.numpy().tobytes())
    return dict(metrics=metrics, eval=json.loads(json.dumps(evals)), weights_sha256=digest.hexdigest())


def close(got, expected, rtol=1e-3, atol=1e-5) -> bool:
    """Equal, or numbers (csv strings or JSON floats) within the tolerance of another machine's last bits."""
    if got == expected:
        return True
    try:
        return math.isclose(float(got), float(expected), rel_tol=rtol, abs_tol=atol)
    except (TypeError, ValueError):
        return False


@pytest.mark.parametrize("threads", THREADS)
@pytest.mark.parametrize("name", list(RUNS))
def test_same_numbers_as_before_the_speed_work(name, threads, tmp_path):
    with open(FIXTURE) as f:
        recorded = {sig: runs[f"{name}@{threads}"] for sig, runs in json.load(f).items()}
    got, signature = tiny_run(name, threads, str(tmp_path)), numerics_signature()
    if signature not in recorded and got in recorded.values():
        return  # this machine computes a recorded machine's numbers exactly
    exact = signature in recorded
    if not exact:  # a regression smaller than the tolerance would pass here: say so in pytest's summary
        warnings.warn(
            f"identical metrics: no record for this machine's numerics ({signature}); compared to the first record "
            "to a tolerance, weights not compared. Record this machine (module docstring) for an exact check."
        )
    expected = recorded[signature if exact else UNRECORDED]
    same = (lambda a, b: a == b) if exact else close  # csv strings: exact repr, so equal strings = equal floats
    assert len(got["metrics"]) == len(expected["metrics"])
    for row_got, row_expected in zip(got["metrics"], expected["metrics"]):
        for column, value in row_expected.items():
            assert same(row_got[column], value), (name, row_expected["iteration"], column, signature)
    assert len(got["eval"]) == len(expected["eval"])
    for eval_got, eval_expected in zip(got["eval"], expected["eval"]):
        assert eval_got.keys() == eval_expected.keys()
        for key, value in eval_expected.items():
            assert same(eval_got[key], value), (name, key, signature)
    if exact:
        assert got["weights_sha256"] == expected["weights_sha256"]


@pytest.mark.parametrize("act_dim", [1, 4, 7, 17, 21])
@pytest.mark.parametrize("threads", [1, 2])
def test_gaussian_formulas_match_torch_distributions_bitwise(act_dim, threads):
    """ppo_stabilize's written-out Gaussian formulas against torch.distributions.Normal: values and gradients
    bit-identical, and the rollout's one log_prob over all T steps equal to T per-step log_probs."""
    import torch

    import ppo_stabilize as ps

    old_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        gen = torch.Generator().manual_seed(act_dim)
        T, N = 40, 128
        raw_std = (0.3 + torch.rand(act_dim, generator=gen)).requires_grad_()
        mean = torch.randn(N, act_dim, generator=gen).requires_grad_()
        x = torch.randn(N, act_dim, generator=gen)
        old_mu, old_sigma = torch.randn(N, act_dim, generator=gen), 0.2 + torch.rand(N, act_dim, generator=gen)

        def losses(use_torch):
            std = raw_std.clamp_min(1e-6).expand_as(mean)
            if use_torch:
                dist = torch.distributions.Normal(mean, std)
                lp, ent = dist.log_prob(x).sum(-1), dist.entropy().sum(-1)
                kl = torch.distributions.kl_divergence(torch.distributions.Normal(old_mu, old_sigma), dist).sum(-1)
            else:
                lp, ent = ps.gaussian_log_prob(x, mean, std).sum(-1), ps.gaussian_entropy(std).sum(-1)
                kl = ps.gaussian_kl(old_mu, old_sigma, mean, std).sum(-1)
            return lp, ent, kl

        got, want = losses(False), losses(True)
        for a, b in zip(got, want):
            assert torch.equal(a, b)
        grads = []
        for parts in (got, want):
            loss = (parts[0].exp() * 0.7).mean() - 0.01 * parts[1].mean() + parts[2].mean()
            grads.append(torch.autograd.grad(loss, (raw_std, mean)))
        for a, b in zip(*grads):
            assert torch.equal(a, b)

        # rollout: all steps at once = step by step
        with torch.inference_mode():
            sigma = raw_std.detach().clamp_min(1e-6).expand(N, act_dim)
            mus, acts = torch.randn(T, N, act_dim, generator=gen), torch.randn(T, N, act_dim, generator=gen)
            whole = ps.gaussian_log_prob(acts, mus, sigma).sum(-1)
            steps = torch.stack([torch.distributions.Normal(mus[t], sigma).log_prob(acts[t]).sum(-1) for t in range(T)])
        assert torch.equal(whole, steps)
    finally:
        torch.set_num_threads(old_threads)


@pytest.mark.parametrize("task", ["cartpole", "double_cartpole", "quadcopter", "franka", "humanoid"])
def test_small_policy_batches_same_on_one_thread_or_two(task):
    """torch_threads_for runs the rollout's and the evaluation's policy steps (up to SMALL_BATCH_ROWS rows) on one
    torch thread whatever --torch-threads says; that is a speed change only if those steps give the same bits on one
    thread as on two: checked for each task's CPU-preset network, at 128 rows and at the SMALL_BATCH_ROWS limit."""
    import torch

    import ppo_stabilize as ps

    cfg = ps.resolve_config(ps.Args(task=task))
    obs_dim = ps.observation_dim(cfg)
    env = ps.StabilizeVecEnv(ps.TASKS[task], 1, sim_threads=1)
    act_dim = env.single_action_space.shape[0]
    env.close()
    torch.manual_seed(0)
    agent = ps.Agent(obs_dim, act_dim, tuple(cfg["hidden"]), cfg["activation"], cfg["init_std"])
    old_threads = torch.get_num_threads()
    try:
        for rows in (128, SMALL_BATCH_ROWS):
            obs = torch.randn(rows, obs_dim) * 3 + 1
            results = []
            for threads in (1, 2):
                torch.set_num_threads(threads)
                normalizer = ps.EmpiricalNormalization(obs_dim)
                with torch.inference_mode():
                    normalizer.update(obs)
                    normalizer.update(obs * 0.5)
                    mean, value = agent.mean_and_value(obs)
                    results.append(
                        (mean, agent.action_std(mean), value, normalizer.mean.clone(), normalizer.var.clone())
                    )
            for a, b in zip(*results):
                assert torch.equal(a, b), (task, rows)
    finally:
        torch.set_num_threads(old_threads)


if __name__ == "__main__":
    import tempfile

    # --record REFERENCE_ROOT: this machine's runs of the ppo_stabilize.py in REFERENCE_ROOT (the reference code)
    if len(sys.argv) != 3 or sys.argv[1] != "--record":
        sys.exit("usage: python tests/test_identical_metrics.py --record REFERENCE_ROOT   (the reference code)")
    ROOT = sys.argv[2]  # tiny_run starts ROOT's ppo_stabilize.py
    with tempfile.TemporaryDirectory() as tmp:
        runs = {f"{name}@{threads}": tiny_run(name, threads, tmp) for name in RUNS for threads in THREADS}
    with open(FIXTURE) as f:
        recorded = json.load(f)
    recorded[numerics_signature()] = runs
    with open(FIXTURE, "w") as f:
        json.dump(recorded, f, indent=1, sort_keys=True)
        f.write("\n")
    print(f"recorded {numerics_signature()!r} in {FIXTURE}")
