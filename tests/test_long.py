"""cpu-long preset and stopping rule (ppo_stabilize.py), and analysis/long_runs.py: save, continue exactly, report."""

import csv
import json
import math
import os
import shutil
import sys

import pytest
from tiny import tiny_run_flags

import ppo_stabilize as ps
from analysis import long_runs
from stabilize_utils.cli import ConfigError
from stabilize_utils.numerics import numerics_signature

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

TINY = tiny_run_flags(iterations=None)


def test_cpu_long_is_the_cpu_preset_with_a_budget_in_env_steps_and_a_stopping_rule():
    cpu, long = (ps.resolve_config(ps.Args(task="acrobot", preset=p)) for p in ("cpu", "cpu-long"))
    assert long["iterations"] == math.ceil(3e8 / (128 * 600)) == 3907
    assert (long["stop_success"], long["stop_dwell"]) == (0.9, 5.0)
    assert {k: v for k, v in long.items() if k not in ("iterations", "preset", "stop_success", "stop_dwell")} == {
        k: v for k, v in cpu.items() if k not in ("iterations", "preset")
    }
    # the budget follows the batch; the CPU preset's configs (and run names) are unchanged: no stop keys
    assert ps.resolve_config(ps.Args(task="acrobot", preset="cpu-long", num_envs=64))["iterations"] == 7813
    assert "stop_success" not in cpu and ps.default_run_name(cpu) == "acrobot__beta0__capnone__full__cpu__s0__39e384c4"
    assert os.path.isdir(os.path.join(ROOT, "results", "beta", ps.default_run_name(cpu)))
    with pytest.raises(ConfigError, match="go together"):
        ps.resolve_config(ps.Args(task="acrobot", stop_success=0.5))
    with pytest.raises(ConfigError, match="--stop-success must be in"):
        ps.resolve_config(ps.Args(task="acrobot", stop_success=1.5, stop_dwell=1.0))


def evals_of(pairs):
    """Synthetic evaluations (success rate, dwell) at iterations 0, 10, 20, ..."""
    return [dict(iteration=10 * i, success_rate=sr, dwell=d, occupancy=0.0) for i, (sr, d) in enumerate(pairs)]


def test_stop_rule_is_the_median_of_the_last_ten_evaluations_on_both_thresholds():
    cfg = dict(stop_success=0.9, stop_dwell=5.0)
    assert not ps.stop_rule_met(cfg, [])
    # the double cart seed 2's last ten when 3 of its last 5 were over the thresholds (their median: 0.922 / 5.09 s):
    # the last ten's median dwell is 3.96 s, not met
    last10 = [(0.906, 2.05), (0.898, 3.54), (0.883, 0.44), (0.883, 3.6), (0.875, 4.31)]
    last10 += [(0.906, 3.39), (0.906, 5.09), (0.945, 5.2), (0.93, 4.9), (0.922, 5.3)]
    assert not ps.stop_rule_met(cfg, evals_of(last10))
    successes = [0.95, 0.92, 0.5, 0.97, 0.9, 0.93, 0.91, 0.96, 0.94, 0.99]
    dwells = [5.1, 5.2, 4.0, 6.0, 5.0, 5.3, 4.9, 5.5, 5.05, 6.2]
    held = evals_of([(0.0, 0.0)] + list(zip(successes, dwells)))
    assert ps.stop_rule_met(cfg, held)  # medians of the last ten: success (0.93 + 0.94) / 2, dwell (5.1 + 5.2) / 2
    assert not ps.stop_rule_met(cfg, held[:9])  # fewer than ten evaluations: never
    assert not ps.stop_rule_met(cfg, evals_of([(0.89, 8.0)] * 10))
    assert not ps.stop_rule_met(cfg, evals_of([(0.95, 4.99)] * 10))
    assert ps.stop_rule_met(cfg, evals_of([(0.9, 5.0)] * 10))
    assert not ps.stop_rule_met({}, evals_of([(1.0, 10.0)] * 10))  # no rule: never


def test_a_met_stopping_rule_ends_the_run_after_its_evaluation(tmp_path, monkeypatch):
    monkeypatch.setattr(ps, "stop_rule_met", lambda cfg, evaluations: ps.has_stopping_rule(cfg) and bool(evaluations))
    runs = str(tmp_path / "runs")
    assert ps.main(["--task", "cartpole", "--preset", "cpu-long", "--iterations", "5", *TINY, "--runs-dir", runs]) == 0
    (run,) = os.listdir(runs)
    with open(os.path.join(runs, run, "summary.json")) as f:
        summary = json.load(f)
    assert summary["stop_rule_met"] and summary["last_iteration"] == 0 and summary["iterations"] == 5
    with open(os.path.join(runs, run, "metrics.csv")) as f:
        assert [r["iteration"] for r in csv.DictReader(f)] == ["0"]
    # resumed with its rule met, it trains nothing: its summary stays summary.json, nothing is set aside
    assert ps.main(["--resume", os.path.join(runs, run), "--no-progress"]) == 0
    assert not [n for n in os.listdir(os.path.join(runs, run)) if n.startswith("summary_ended_at_")]
    with open(os.path.join(runs, run, "summary.json")) as f:
        assert json.load(f)["last_iteration"] == 0


def test_standing_reads_the_median_rule_and_names_runs_the_single_evaluation_rule_stopped():
    cfg = dict(stop_success=0.9, stop_dwell=5.0)
    spike = evals_of([(0.99, 0.25), (0.99, 0.68), (0.99, 0.69), (0.99, 4.19), (0.99, 5.52)])
    held = evals_of([(0.95, 5.1)] * 10)
    assert long_runs.standing(dict(cfg=cfg, evals=held, summary=None)) == "stopping rule met"
    assert long_runs.standing(dict(cfg=cfg, evals=spike, summary=None)) == "in progress"
    stopped = dict(stop_rule_met=True)
    assert long_runs.standing(dict(cfg=cfg, evals=spike, summary=stopped)) == "stopped at one evaluation"
    spent = dict(stop_rule_met=False)
    assert long_runs.standing(dict(cfg=cfg, evals=spike[:4], summary=spent)) == "budget spent"


def records_without_clock(metrics_csv, eval_jsonl=None):
    """metrics.csv rows, then eval.jsonl lines if given, without the columns that measure time."""
    with open(metrics_csv) as f:
        rows = [{k: v for k, v in r.items() if k not in ("wall_s", "sps")} for r in csv.DictReader(f)]
    if eval_jsonl is not None:
        with open(eval_jsonl) as f:
            rows += [{k: v for k, v in json.loads(line).items() if k != "wall_s"} for line in f]
    return rows


def metrics_without_clock(run_dir):
    return records_without_clock(os.path.join(run_dir, "metrics.csv"))


def test_save_then_continue_on_a_fresh_machine_reproduces_the_uninterrupted_run(tmp_path, capsys):
    flags = ["--task", "pendubot", "--preset", "cpu-long", *TINY]
    whole, runs, saved = str(tmp_path / "whole"), str(tmp_path / "runs"), str(tmp_path / "long")
    assert ps.main([*flags, "--iterations", "4", "--runs-dir", whole]) == 0
    assert ps.main([*flags, "--iterations", "2", "--runs-dir", runs]) == 0
    (name,) = os.listdir(runs)
    assert long_runs.main(["save", "--runs-dir", runs, "--long-dir", saved]) == 0
    kept = sorted(os.listdir(os.path.join(saved, name, "checkpoints")))
    assert kept == ["best.pt", "model_1.pt"]  # only the latest and the best checkpoint
    with open(os.path.join(runs, name, "summary.json"), "a") as f:  # a finished run touched again: its clock only
        f.write(" ")
    capsys.readouterr()
    assert long_runs.main(["save", "--runs-dir", runs, "--long-dir", saved]) == 0
    assert "holds iteration 1 already, left as it is" in capsys.readouterr().out
    with open(os.path.join(saved, name, "summary.json")) as f:
        assert not f.read().endswith(" ")
    assert not os.path.exists(os.path.join(saved, name, ".lock"))
    shutil.rmtree(runs)  # a fresh machine: no runs/
    assert long_runs.main(["continue", name, "--iterations", "4", "--runs-dir", runs, "--long-dir", saved]) == 0
    assert metrics_without_clock(os.path.join(runs, name)) == metrics_without_clock(
        os.path.join(whole, os.listdir(whole)[0])
    )
    with open(os.path.join(runs, name, "metrics.csv"), "rb") as f:  # one line ending, resumed or not
        assert b"\r" not in f.read()
    # save never replaces a later checkpoint by an older one; continue sets an older runs/ copy aside
    assert long_runs.main(["save", "--runs-dir", runs, "--long-dir", saved]) == 0
    assert "model_3.pt" in os.listdir(os.path.join(saved, name, "checkpoints"))
    # the summary of the run as it first ended (iteration 1), set aside by the resume, is saved with it
    for record, last in (("summary_ended_at_1.json", 1), ("summary.json", 3)):
        with open(os.path.join(saved, name, record)) as f:
            assert json.load(f)["last_iteration"] == last
    # segments.jsonl: which machine trained which iterations, one line per save that added iterations
    with open(os.path.join(saved, name, "segments.jsonl")) as f:
        segments = [json.loads(line) for line in f]
    assert [s["iterations"] for s in segments] == [[0, 1], [2, 3]]
    assert all(s["machine"] == numerics_signature() and s["cpu"] for s in segments)
    os.remove(os.path.join(runs, name, "checkpoints", "model_3.pt"))
    capsys.readouterr()
    assert long_runs.main(["save", "--runs-dir", runs, "--long-dir", saved]) == 0
    assert "later checkpoint, left as it is" in capsys.readouterr().out
    with open(os.path.join(saved, name, "segments.jsonl")) as f:
        assert len(f.readlines()) == 2  # nothing saved, nothing added
    # the saved copy has done its budget: continuing it without a larger one is refused, nothing changed
    assert long_runs.main(["continue", name, "--runs-dir", runs, "--long-dir", saved]) == 2
    assert "give --iterations above 4" in capsys.readouterr().err
    assert long_runs.main(["continue", name, "--iterations", "5", "--runs-dir", runs, "--long-dir", saved]) == 0
    assert any(n.startswith(name + ".older_") for n in os.listdir(runs))
    assert long_runs.main(["report", "--long-dir", saved]) == 0
    assert os.path.exists(os.path.join(saved, "pendubot.png")) and os.path.exists(os.path.join(saved, "table.md"))


FIXTURE = os.path.join(ROOT, "tests", "fixtures", "long_tiny")  # a tiny saved run: python tests/test_long.py --record
TINY_FLAGS = ["--task", "pendubot", "--preset", "cpu-long", *TINY]


def record_tiny_fixture():
    """A tiny cpu-long run trained 4 iterations without a stop (its metrics.csv and eval.jsonl kept as
    uninterrupted_*) and the same run stopped after 2 and saved by `long.py save` into FIXTURE/<run>/."""
    import tempfile

    shutil.rmtree(FIXTURE, ignore_errors=True)
    os.makedirs(FIXTURE)
    with tempfile.TemporaryDirectory() as tmp:
        whole, part = os.path.join(tmp, "whole"), os.path.join(tmp, "part")
        assert ps.main([*TINY_FLAGS, "--iterations", "4", "--runs-dir", whole]) == 0
        assert ps.main([*TINY_FLAGS, "--iterations", "2", "--runs-dir", part]) == 0
        (name,) = os.listdir(whole)
        for record in ("metrics.csv", "eval.jsonl"):
            shutil.copy(os.path.join(whole, name, record), os.path.join(FIXTURE, f"uninterrupted_{record}"))
        assert long_runs.main(["save", "--runs-dir", part, "--long-dir", FIXTURE]) == 0
    print(f"recorded {name} ({numerics_signature()}) in {FIXTURE}")


def test_a_committed_run_continued_in_a_fresh_clone_equals_the_uninterrupted_run(tmp_path):
    # Only the files git tracks travel (a fresh clone), the run was saved on the machine its segments.jsonl names,
    # and is continued here by the documented command. Same numerics signature: equal to the last bit; another one:
    # equal to rounding carried through training (tests/test_identical_metrics.py's tolerance).
    import subprocess

    listed = subprocess.run(["git", "ls-files", "-z", FIXTURE], cwd=ROOT, capture_output=True)
    files = [f for f in listed.stdout.decode().split("\0") if f] if listed.returncode == 0 else []
    if not files:
        pytest.skip("not a git checkout with the fixture committed")
    fixture = os.path.relpath(FIXTURE, ROOT)
    clone = tmp_path / "clone"
    for path in files:
        os.makedirs(clone / os.path.dirname(os.path.relpath(path, fixture)), exist_ok=True)
        shutil.copy(os.path.join(ROOT, path), clone / os.path.relpath(path, fixture))
    (name,) = [d for d in os.listdir(clone) if os.path.isdir(clone / d)]
    runs = str(tmp_path / "runs")
    assert long_runs.main(["continue", name, "--iterations", "4", "--runs-dir", runs, "--long-dir", str(clone)]) == 0
    with open(clone / name / "segments.jsonl") as f:
        recorded_on = json.loads(f.readline())["machine"]
    expected = records_without_clock(clone / "uninterrupted_metrics.csv", clone / "uninterrupted_eval.jsonl")
    got = records_without_clock(os.path.join(runs, name, "metrics.csv"), os.path.join(runs, name, "eval.jsonl"))
    assert [r["iteration"] for r in got] == ["0", "1", "2", "3", 0, 1, 2, 3]
    if numerics_signature() == recorded_on:
        assert got == expected
    else:
        for g, e in zip(got, expected):
            assert g.keys() == e.keys()
            for k in g:
                a, b = float(g[k]), float(e[k])
                assert (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-3, abs_tol=1e-6), (k, a, b)


def test_report_draws_the_plain_condition_solid_and_the_contrasts_after_it():
    cfgs = [
        dict(beta=0.01, velocity_cap=None, obs="full"),
        dict(beta=0.0, velocity_cap=None, obs="no-velocity"),
        dict(beta=1.0, velocity_cap=4.0, obs="full"),
        dict(beta=0.0, velocity_cap=None, obs="full"),
    ]
    order = sorted((long_runs.condition_of(c) for c in cfgs), key=long_runs.condition_order)
    assert order == [(0.0, None, "full"), (0.01, None, "full"), (1.0, 4.0, "full"), (0.0, None, "no-velocity")]
    assert long_runs.LINE_STYLES[0] == "-"


def test_bad_input_is_one_line(tmp_path, capsys):
    assert long_runs.main(["continue", "nope", "--long-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"error: nope: not a saved run of {tmp_path}"]
    assert long_runs.main(["save", "--runs-dir", str(tmp_path / "missing")]) == 2
    assert not os.path.exists(tmp_path / "missing")


def test_saved_checkpoints_are_not_ignored_by_git():
    # results/long/<run>/checkpoints/*.pt must reach the repository (a later run on another machine continues from them)
    import subprocess

    if subprocess.run(["git", "rev-parse", "--git-dir"], cwd=ROOT, capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    path = "results/long/some_run/checkpoints/model_10.pt"
    ignored = subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT).returncode == 0
    assert (
        not ignored
        and subprocess.run(["git", "check-ignore", "-q", "runs/x/checkpoints/model_1.pt"], cwd=ROOT).returncode == 0
    )


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python tests/test_long.py --record   (rewrites tests/fixtures/long_tiny)")
    record_tiny_fixture()
