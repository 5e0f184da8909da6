"""Where a record comes from and what its summary leads with: the commit (a clone's HEAD, or a `git archive`
snapshot's export-subst file), the command line and the numerics signature in summary.json; the test-bank figure at
the headline's checkpoint (the paper-cadence best); the end-of-run printout in README's order."""

import json
import os
import subprocess
import tarfile

import pytest
import torch
from tiny import tiny_run_flags

import ppo_stabilize as ps
from stabilize_utils import provenance as prov
from stabilize_utils.numerics import numerics_signature
from stabilize_utils.statistics import meets_rule, run_statistics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_a_finished_run_records_its_provenance_and_the_headline_on_the_test_bank(tmp_path, capsys):
    argv = [*tiny_run_flags(iterations=4), "--task", "cartpole", "--runs-dir", str(tmp_path), "--run-name", "r"]
    assert ps.main(argv) == 0
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    record = summary["provenance"]
    assert record["numerics"] == numerics_signature()
    assert record["command"] == "python ppo_stabilize.py " + " ".join(argv)
    head = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # a clone: its HEAD, and whether its tracked files differ from it
        assert record["commit"] == head.stdout.strip() and record["dirty"] in (True, False)
    # the headline is the paper-cadence best of the selection bank; its own checkpoint, replayed on the test bank
    evaluations = [json.loads(line) for line in (tmp_path / "r" / "eval.jsonl").read_text().splitlines()]
    stats = run_statistics(evaluations)
    assert summary["paper_cadence_best"] == stats["paper_cadence_best"]
    assert summary["last10_median"] == stats["last10_median"]
    assert summary["rule_met"] == meets_rule(stats["paper_cadence_best"])
    headline = summary["paper_cadence_best"]["iteration"]
    assert summary["paper_cadence_best_test"]["iteration"] == headline
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())
    again = ps.test_bank_evaluation(cfg, str(tmp_path / "r"), 3, sim_threads=1, headline_iteration=headline)
    assert again["paper_cadence_best_test"] == summary["paper_cadence_best_test"]
    ckpt = torch.load(tmp_path / "r" / "checkpoints" / f"model_{headline}.pt", weights_only=False)
    assert ckpt["iteration"] == headline
    # the printout leads with the rule and the headline, the best of all evaluations last
    lines = [line.strip() for line in out.splitlines()]
    start = next(i for i, line in enumerate(lines) if line.startswith("reproduction rule"))
    assert lines[start + 1].startswith("paper-cadence best") and lines[start + 2].startswith("on the test bank")
    assert lines[start + 3].startswith("last-10 median") and lines[start + 4].startswith("final")
    assert [line for line in lines if line.startswith("best of all")] and lines[start].endswith(
        "met" if summary["rule_met"] else "not met"
    )


def test_a_git_archive_snapshot_names_its_commit(tmp_path, monkeypatch):
    # git archive fills in stabilize_utils/release.txt (.gitattributes: export-subst); no .git in the snapshot
    head = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True)
    listed = subprocess.run(["git", "-C", ROOT, "ls-tree", "HEAD", "stabilize_utils/release.txt"], capture_output=True)
    if head.returncode != 0 or not listed.stdout:
        pytest.skip("not a clone whose HEAD has the release file")
    archive = tmp_path / "snapshot.tar"
    subprocess.run(
        ["git", "-C", ROOT, "archive", "-o", str(archive), "HEAD", "stabilize_utils/release.txt"], check=True
    )
    with tarfile.open(archive) as tar:
        tar.extractall(tmp_path / "snapshot", filter="data")
    monkeypatch.setattr(prov, "ROOT", str(tmp_path / "snapshot"))
    monkeypatch.setattr(prov, "RELEASE_FILE", str(tmp_path / "snapshot" / "stabilize_utils" / "release.txt"))
    assert prov.code_commit() == dict(commit=head.stdout.strip(), dirty=None)


def test_an_unfilled_release_file_gives_no_commit(tmp_path, monkeypatch):
    monkeypatch.setattr(prov, "ROOT", str(tmp_path))  # no .git here
    (tmp_path / "release.txt").write_text("$Format:%H$\n")
    monkeypatch.setattr(prov, "RELEASE_FILE", str(tmp_path / "release.txt"))
    assert prov.code_commit() == dict(commit=None, dirty=None)
