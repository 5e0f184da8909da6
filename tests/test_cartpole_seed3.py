"""Smoke test of analysis/cartpole_seed3.py: one iteration of one seed, its CSV and table, and the check that the
re-run reproduces the committed record."""

import csv

from analysis import cartpole_seed3


def test_one_iteration_reproduces_the_record_and_writes_the_table(tmp_path, capsys):
    out = tmp_path / "out"
    assert cartpole_seed3.main(["--seeds", "3", "--iterations", "1", "--out", str(out)]) == 0
    (row,) = list(csv.DictReader(open(out / "first_iterations.csv")))
    assert row["seed"] == "3" and row["iteration"] == "0"
    assert 0 <= float(row["advantage_positive"]) <= 1 and float(row["value_abs_mean"]) >= 0
    table = (out / "table.md").read_text()
    assert "| 3 |" in table and "equal to the record" in table
    assert cartpole_seed3.main(["--iterations", "0", "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error: --iterations 0")
