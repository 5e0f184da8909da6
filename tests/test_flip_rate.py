"""analysis/flip_rate.py on synthetic records: rule-outcome flips and dwell moves per task, paired by run name."""

import json

from analysis import flip_rate


def record(folder, name, task, seed, dwell, success=1.0, numerics="A"):
    path = folder / name
    path.mkdir(parents=True)
    best = dict(iteration=10, dwell=dwell, success_rate=success, occupancy=0.5)
    summary = dict(task=task, seed=seed, paper_cadence_best=best, provenance=dict(numerics=numerics))
    (path / "summary.json").write_text(json.dumps(summary))


def test_flips_and_dwell_moves_per_task(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for seed, (d1, d2) in enumerate([(6.0, 6.1), (7.1, 0.8), (5.2, 4.9)]):  # seeds 1 and 2 cross dwell 5 s
        record(a, f"cartpole_s{seed}", "cartpole", seed, d1)
        record(b, f"cartpole_s{seed}", "cartpole", seed, d2, numerics="B")
    record(a, "pendubot_s0", "pendubot", 0, 1.0)
    record(b, "pendubot_s0", "pendubot", 0, 1.5, numerics="B")
    record(a, "only_here", "pendubot", 1, 9.0)  # unpaired: left out
    out = tmp_path / "table.md"
    assert flip_rate.main(["--records", str(a), "--reruns", str(b), "--out", str(out)]) == 0
    table = out.read_text()
    assert "| cartpole | 3 | 2 of 3 (seeds 1 2) | 6.30 | 0.30 |" in table  # |Δ|: 0.1, 6.3, 0.3
    assert "| pendubot | 1 | 0 of 1 | 0.50 | 0.50 |" in table
    assert "Records: A. Reruns: B." in table


def test_no_paired_record_is_a_one_line_error(tmp_path, capsys):
    record(tmp_path / "a", "x", "cartpole", 0, 6.0)
    (tmp_path / "b").mkdir()
    assert flip_rate.main(["--records", str(tmp_path / "a"), "--reruns", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: no run in both folders")
