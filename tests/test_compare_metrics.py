"""analysis/compare_metrics.py: where two runs' curves part, on synthetic metrics.csv files; bad input exits 2."""

import os

from analysis import compare_metrics


def write_run(folder, returns):
    os.makedirs(folder)
    with open(os.path.join(folder, "metrics.csv"), "w") as f:
        f.write("iteration,mean_return\n" + "".join(f"{i},{r!r}\n" for i, r in enumerate(returns)))
    return str(folder)


def test_first_parting_and_table(tmp_path, capsys):
    a = write_run(tmp_path / "a", [-100.0, -90.0, -80.0, -70.0])
    b = write_run(tmp_path / "b", [-100.0 * (1 + 1e-9), -90.0 * (1 + 1e-4), -80.0 * 1.01, -50.0])
    assert compare_metrics.first_parting({0: 1.0, 1: 2.0}, {0: 1.0, 1: 2.0}, 1e-3) is None
    assert compare_metrics.main([a, b, "--iterations", "0", "2", "--rtol", "1e-3"]) == 0
    out = capsys.readouterr().out
    assert "| 0 | -100 | -100.0000001 | 1.0e-09 |" in out and "| 2 | -80 | -80.8 | 9.9e-03 |" in out
    assert "first relative difference > 0.001: at iteration 2 (common iterations: 4)" in out


def test_bad_input_exits_2(tmp_path, capsys):
    a = write_run(tmp_path / "a", [1.0])
    assert compare_metrics.main([a, str(tmp_path), "--column", "mean_return"]) == 2
    assert "no metrics.csv or curves.csv" in capsys.readouterr().err
    assert compare_metrics.main([a, a, "--column", "nope"]) == 2
    assert "not a column of" in capsys.readouterr().err
    assert compare_metrics.main([a, a, "--rtol", "-1"]) == 2
