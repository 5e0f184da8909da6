"""analysis/grid_tables.py collect: summaries are filtered, copied, and aggregated with the population std."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def fake_run(runs, name, task, seed, dwell, success, beta=0.0):
    d = runs / name
    d.mkdir(parents=True)
    ev = dict(success_rate=success, dwell=dwell, occupancy=0.1, iteration=9)
    (d / "summary.json").write_text(
        json.dumps(
            dict(
                task=task,
                beta=beta,
                velocity_cap=None,
                obs="full",
                preset="cpu",
                seed=seed,
                env_steps=1000,
                wall_s=60.0 * (seed + 1),
                final=ev,
                best=ev,
                machine="test",
            )
        )
    )
    for f in ("metrics.csv", "config.json"):
        (d / f).write_text("{}\n")
    (d / "eval.jsonl").write_text(json.dumps(dict(ev, iteration=0, dwell=0.0)) + "\n" + json.dumps(ev) + "\n")


def test_collect_table(tmp_path):
    runs = tmp_path / "runs"
    fake_run(runs, "a", "cartpole", 0, 2.0, 1.0)
    fake_run(runs, "b", "cartpole", 1, 4.0, 0.5)
    fake_run(runs, "c", "cartpole", 2, 6.0, 0.0, beta=1.0)  # other beta: left out
    out = tmp_path / "res"
    r = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "analysis", "grid_tables.py"),
            "collect",
            "--runs-dir",
            str(runs),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    table = json.loads((out / "table.json").read_text())
    row = table["cartpole"]
    assert row["seeds"] == [0, 1]
    assert row["final_dwell"] == pytest.approx([3.0, 1.0])  # mean, population std
    assert row["final_success"] == pytest.approx([0.75, 0.25])
    assert row["cadence_dwell"] == pytest.approx([3.0, 1.0])  # the best of the two evaluations of each run
    assert row["last10_dwell"] == pytest.approx([1.5, 0.5])  # the median of 0 and the dwell
    assert sorted(os.listdir(out)) == ["a", "b", "table.json", "table.md"]
    assert "| cartpole | 0,1 |" in (out / "table.md").read_text()


def test_collect_filters_and_conditions(tmp_path):
    runs, records = tmp_path / "runs", tmp_path / "records"
    fake_run(runs, "cartpole_damp10__beta0__s0", "cartpole", 0, 1.0, 1.0)
    fake_run(runs, "cartpole_damp10__beta0__s5", "cartpole", 5, 9.0, 1.0)  # seed not asked for: left out
    fake_run(records, "cartpole__beta1__s0", "cartpole", 0, 3.0, 0.5, beta=1.0)
    fake_run(records, "double_cartpole__beta0__s0", "double_cartpole", 0, 7.0, 1.0)  # prefix does not match
    (runs / "cartpole_damp10__beta0__s0" / "config.json").write_text(json.dumps(dict(cart_damping=10.0)))
    out = tmp_path / "res"
    r = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "analysis", "grid_tables.py"),
            "collect",
            "--runs-dir",
            str(runs),
            str(records),
            "--name-prefix",
            "cartpole_",
            "--seeds",
            "0",
            "--beta",
            "None",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    table = json.loads((out / "table.json").read_text())
    assert sorted(table) == sorted(["cartpole_damp10 β=0", "cartpole β=1"])
    assert table["cartpole β=1"]["best_dwell"] == pytest.approx([3.0, 0.0])
    r = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "analysis", "grid_tables.py"),
            "collect",
            "--runs-dir",
            str(tmp_path / "missing"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "missing is not a folder" in r.stderr
