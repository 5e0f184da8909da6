"""The reported statistics of a run (docs/ppo_stabilize.md, Reported statistics) on synthetic evaluations, and the
held-out test bank: drawn apart from the selection bank, recorded at the end of every run and replayed for saved
long runs."""

import json
import os
import shutil

import numpy as np
from tiny import tiny_run_flags

import ppo_stabilize as ps
from analysis import long_runs
from stabilize_utils.statistics import median_of_last, paper_cadence, run_statistics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def evals_of(dwells, success=0.5):
    return [dict(iteration=10 * i, success_rate=success, dwell=d, occupancy=d / 10) for i, d in enumerate(dwells)]


def test_paper_cadence_is_16_evenly_spaced_evaluations_first_and_last_included():
    evals = evals_of(range(41))  # a CPU-preset run: iterations 0, 10, ..., 400
    picked = [e["iteration"] // 10 for e in paper_cadence(evals)]
    assert picked == [0, 3, 5, 8, 11, 13, 16, 19, 21, 24, 27, 29, 32, 35, 37, 40]  # round(40 k / 15), by hand
    assert [e["iteration"] for e in paper_cadence(evals_of(range(5)))] == [0, 10, 20, 30, 40]  # fewer: all
    assert paper_cadence([]) == []
    assert len(paper_cadence(evals_of(range(391)))) == 16  # a long run


def test_paper_cadence_best_ignores_a_spike_between_its_evaluations():
    dwells = [1.0] * 41
    dwells[1] = 9.0  # position 1 is not one of the 16
    dwells[3] = 2.0
    stats = run_statistics(evals_of(dwells))
    assert stats["best_all"]["dwell"] == 9.0 and stats["best_all"]["iteration"] == 10
    assert stats["paper_cadence_best"]["dwell"] == 2.0 and stats["paper_cadence_best"]["iteration"] == 30
    assert stats["final"]["iteration"] == 400


def test_median_of_the_last_ten_evaluations_per_metric():
    evals = evals_of([9.0, 9.0] + [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 100.0])
    median = run_statistics(evals)["last10_median"]
    assert median == dict(success_rate=0.5, dwell=4.5, occupancy=0.45)  # (4 + 5) / 2; the first two left out
    assert median_of_last([], 10) is None
    assert run_statistics([]) == dict(paper_cadence_best=None, final=None, last10_median=None, best_all=None)


def test_the_test_bank_is_fixed_from_the_same_distribution_and_not_the_selection_bank():
    task = ps.TASKS["pendubot"]
    selection, test, again = ps.start_bank(task, 128), ps.start_bank(task, 128, ps.TEST_BANK_SEED), None
    again = ps.start_bank(task, 128, ps.TEST_BANK_SEED)
    for a, b, c in zip(selection, test, again):
        assert a.shape == b.shape and np.array_equal(b, c)
    assert not np.allclose(selection[0], test[0])
    # same distribution: the hanging pose perturbed by the same noise (means within 3 standard errors)
    q_sel, q_test = selection[0], test[0]
    se = np.sqrt(q_sel.var(axis=0) / 128 + q_test.var(axis=0) / 128)
    assert np.all(np.abs(q_sel.mean(axis=0) - q_test.mean(axis=0)) <= 3 * se + 1e-12)


def test_every_run_records_best_and_final_on_the_test_bank(tmp_path):
    runs = str(tmp_path / "runs")
    assert ps.main(["--task", "cartpole", *tiny_run_flags(iterations=3), "--runs-dir", runs]) == 0
    (name,) = os.listdir(runs)
    run_dir = os.path.join(runs, name)
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    assert summary["run_name"] == name and "run_dir" not in summary  # no machine's path in the record
    assert summary["final_test"]["iteration"] == summary["final"]["iteration"] == 2
    assert summary["best_test"]["iteration"] == summary["best"]["iteration"]
    for key in ("best_test", "final_test"):
        assert set(summary[key]) == {"iteration", "success_rate", "dwell", "occupancy"}
    # the figures are the checkpoint's policy on the test bank, eq. 7 as at every evaluation
    cfg = json.load(open(os.path.join(run_dir, "config.json")))
    ckpt = ps.load_checkpoint(os.path.join(run_dir, "checkpoints", "model_2.pt"), cfg)
    env = ps.env_for(cfg, 4, 1)
    again = ps.evaluate(
        ps.agent_from_checkpoint(ckpt, cfg), env, ps.start_bank(env.task, 4, ps.TEST_BANK_SEED), "cpu", None
    )
    env.close()
    assert again["dwell"] == summary["final_test"]["dwell"]
    assert again["success_rate"] == summary["final_test"]["success_rate"]

    # long.py test-bank writes the same keys for a saved run, by replay, and drops an absolute run_dir
    long_dir = str(tmp_path / "long")
    shutil.copytree(run_dir, os.path.join(long_dir, name))
    path = os.path.join(long_dir, name, "summary.json")
    old = {k: v for k, v in summary.items() if k not in ("best_test", "final_test")}
    old["run_dir"] = "/somewhere/runs/" + name
    json.dump(old, open(path, "w"))
    assert long_runs.main(["test-bank", "--long-dir", long_dir]) == 0
    replayed = json.load(open(path))
    assert replayed["best_test"] == summary["best_test"] and replayed["final_test"] == summary["final_test"]
    assert "run_dir" not in replayed and replayed["run_name"] == name
    assert long_runs.main(["test-bank", "--long-dir", long_dir, "--runs", "nope"]) == 2
