"""analysis/late_trend.py: the t quantile, the widened slope interval and its verdicts, and the table it writes."""

import os

import numpy as np
import pytest

from analysis import late_trend as lt


def test_t_quantiles_match_the_tables():
    # two-sided 95 % critical values of Student's t
    for df, value in ((1, 12.706), (2, 4.303), (10, 2.228), (30, 2.042)):
        assert lt.t_quantile(0.975, df) == pytest.approx(value, abs=2e-3)


def test_slope_interval_and_verdicts():
    x = np.arange(100, dtype=float)
    wiggle = 0.01 * (-1.0) ** np.arange(100)  # alternating residuals: negative autocorrelation, clipped to rho = 0
    rising = lt.trend(x, 2.0 + 0.03 * x + wiggle)
    assert rising["slope"] == pytest.approx(3.0, abs=1e-3) and rising["verdict"] == "rising"
    assert lt.trend(x, 5.0 - 0.01 * x + wiggle)["verdict"] == "falling"
    flat = lt.trend(x, 1.0 + wiggle)
    assert flat["verdict"] == "flat" and flat["lo"] < 0 < flat["hi"]
    # a correlated residual widens the interval by sqrt((1 + rho) / (1 - rho))
    y = 0.001 * x + np.sin(x / 10)
    plain, wide = lt.fit(x, y, rho=0.0), lt.fit(x, y, rho=0.6)
    assert wide[1] / plain[1] == pytest.approx(2.0) and wide[2] == int(100 * 0.4 / 1.6) - 2
    assert lt.trend(x[:3], x[:3]) is None  # too few points for a line and its error


def test_table_from_committed_style_records(tmp_path):
    run = tmp_path / "beta" / "cartpole__beta0__capnone__full__cpu__s0__0123abcd"
    run.mkdir(parents=True)
    lines = ["iteration,mean_r0,eval_dwell"]
    for it in range(150):
        dwell = f"{0.02 * it:.2f}" if it % 10 == 9 else ""
        lines.append(f"{it},{-3.0 + 0.01 * it + 0.001 * (-1) ** it:.4f},{dwell}")
    (run / "curves.csv").write_text("\n".join(lines) + "\n")
    out = str(tmp_path / "trend")
    lt.main(lt.Args(experiments=[str(tmp_path / "beta")], last=100, out=out))
    table = open(out + ".md").read()
    assert "| cartpole | full | none | 0 | 0 | 50-149 |" in table
    row = open(out + ".csv").read().splitlines()[1].split(",")
    assert row[14] == "rising" and float(row[10]) == pytest.approx(1.0, abs=1e-3)  # r0 +0.01 per iteration
    assert row[19] == "rising" and float(row[15]) == pytest.approx(2.0, abs=1e-3) and row[20] == "10"
    # a run shorter than the window is fitted over all of it, and its window says so
    lt.main(lt.Args(experiments=[str(tmp_path / "beta")], last=1000, out=out))
    assert "| cartpole | full | none | 0 | 0 | 0-149 |" in open(out + ".md").read()


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize(
    "experiments,last,committed",
    [(lt.Args().experiments, 100, "results/late_trend"), (["results/long"], 1000, "results/long/late_trend")],
)
def test_the_committed_trend_tables_match_the_records(tmp_path, monkeypatch, experiments, last, committed):
    # the commands of results/README.md, written to a temporary place: a record added without them fails here
    monkeypatch.chdir(ROOT)
    out = str(tmp_path / "trend")
    lt.main(lt.Args(experiments=experiments, last=last, out=out))
    written = (
        open(out + ".md").read().replace(f" --out {out}", "" if committed == lt.Args().out else f" --out {committed}")
    )
    assert written == open(committed + ".md").read()  # the command in its header: the committed one
    assert open(out + ".csv").read() == open(committed + ".csv").read()
