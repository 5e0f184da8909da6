"""analysis/hold_window.py: a long run continued a fixed window past its stop with no stopping rule, read over the
window alone (selection-bank median, the same checkpoints on the test bank); interrupted windows continue."""

import json
import shutil

from analysis import hold_window as hw

FIXTURE = "tests/fixtures/long_tiny/pendubot__beta0__capnone__full__cpu-long__s0__4348b647"


def stopped_copy(tmp_path):
    """The tiny long run, marked as ended by its stopping rule at its last checkpoint (iteration 1)."""
    run = tmp_path / "long" / "run"
    shutil.copytree(FIXTURE, run)
    summary = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps(dict(summary, stop_rule_met=True, last_iteration=1)))
    return run


def test_the_window_trains_past_the_stop_and_is_read_over_the_window_only(tmp_path, capsys):
    run = stopped_copy(tmp_path)
    before = {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    dirs = ["--long-dir", str(tmp_path / "long"), "--runs-dir", str(tmp_path / "runs")]
    dirs += ["--saved-dir", str(tmp_path / "out")]
    assert hw.main(["run", "run", "--window", "3", *dirs]) == 0
    window = tmp_path / "runs" / "run"
    cfg = json.loads((window / "config.json").read_text())
    assert "stop_success" not in cfg and "stop_dwell" not in cfg and cfg["iterations"] == 5  # stop 1 + 1 + 3
    evals = [json.loads(line) for line in (window / "eval.jsonl").read_text().splitlines()]
    assert [e["iteration"] for e in evals] == [0, 1, 2, 3, 4]  # the long run's, then the window's
    tested = [json.loads(line)["iteration"] for line in (window / "test_bank.jsonl").read_text().splitlines()]
    assert tested == [2, 3, 4]
    stats = hw.window_statistics(str(window))
    assert stats["evaluations"] == 3 and stats["complete"] and stats["stop"] == 1
    assert {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before  # the long run is only read
    # run again: nothing left to train or replay, nothing changes
    again = {p.name: p.read_bytes() for p in window.rglob("*.jsonl")}
    assert hw.main(["run", "run", "--window", "3", *dirs]) == 0
    assert {p.name: p.read_bytes() for p in window.rglob("*.jsonl")} == again
    assert hw.main(["save", "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out")]) == 0
    assert hw.main(["report", "--out-dir", str(tmp_path / "out")]) == 0
    assert "| run | 1 | 3 |" in (tmp_path / "out" / "table.md").read_text()


def test_a_run_its_stop_did_not_end_is_refused(tmp_path, capsys):
    shutil.copytree(FIXTURE, tmp_path / "long" / "run")
    dirs = ["--long-dir", str(tmp_path / "long"), "--runs-dir", str(tmp_path / "runs")]
    assert hw.main(["run", "run", *dirs, "--saved-dir", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "its stopping rule did not end it" in err
    assert not (tmp_path / "runs").exists()


def test_a_window_saved_part_way_continues_on_a_fresh_machine(tmp_path):
    stopped_copy(tmp_path)
    dirs = ["--long-dir", str(tmp_path / "long"), "--saved-dir", str(tmp_path / "out")]
    assert hw.main(["run", "run", "--window", "2", *dirs, "--runs-dir", str(tmp_path / "a")]) == 0
    assert hw.main(["save", "--runs-dir", str(tmp_path / "a"), "--out-dir", str(tmp_path / "out")]) == 0
    # a longer window on another machine (no runs folder): from the saved window's latest checkpoint, not the stop
    assert hw.main(["run", "run", "--window", "3", *dirs, "--runs-dir", str(tmp_path / "b")]) == 0
    evals = [json.loads(line)["iteration"] for line in (tmp_path / "b" / "run" / "eval.jsonl").read_text().splitlines()]
    metrics = (tmp_path / "b" / "run" / "metrics.csv").read_text().splitlines()[1:]
    assert evals == [0, 1, 2, 3, 4] and [int(r.split(",")[0]) for r in metrics] == [0, 1, 2, 3, 4]
    assert (tmp_path / "b" / "run" / "checkpoints" / "model_3.pt").exists()  # the saved latest, continued from
    assert not (tmp_path / "b" / "run" / "checkpoints" / "model_2.pt").exists()
