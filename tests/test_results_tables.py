"""analysis/results_tables.py: RESULTS.md's and README.md's generated tables equal what the committed records give.

python -m pytest -q tests/test_results_tables.py
"""

import json
import os
import re
import shutil

import numpy as np
import pytest

from analysis import grid_tables, long_runs
from analysis import results_tables as rt
from stabilize_utils.statistics import run_statistics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("stabilize_utils", "analysis", "benchmarks", "tests")  # with the scripts at the top: the code

FILES = [os.path.join(ROOT, "RESULTS.md"), os.path.join(ROOT, "README.md")]


def block_text(text: str, name: str) -> str:
    m = re.search(re.escape(rt.BEGIN.format(name)) + r"(.*?)" + re.escape(rt.END.format(name)), text, re.S)
    assert m, f"no block {name}"
    return m.group(1)


def test_committed_blocks_match_the_records(capsys):
    assert rt.main(["--check"]) == 0, capsys.readouterr().out
    results, readme = (open(p).read() for p in FILES)
    first_table = lambda text: text.strip().split("\n\n")[0]  # noqa: E731
    claims = lambda text: re.findall(r"^\| (.+?) \| ", first_table(text), re.M)[2:]  # noqa: E731 (past the header)
    assert claims(block_text(results, "verdict-detail")) == claims(block_text(readme, "verdict"))  # same claims
    assert set(re.findall(r"BEGIN GENERATED: (\S+) -->", results)) == set(rt.BLOCKS) - set(rt.HOMED_ELSEWHERE)
    assert re.findall(r"BEGIN GENERATED: (\S+) -->", readme) == ["findings", "main-job", "task-clock", "verdict"]
    with open(os.path.join(ROOT, "docs", "to_ipopt.md")) as f:  # the solve-time table's home
        assert re.findall(r"BEGIN GENERATED: (\S+) -->", f.read()) == ["ipopt-solve-time"]


def fake_run(folder, seed, best_dwell, best_success, task="cartpole", beta=0.0):
    run = folder / f"{task}__beta{beta:g}__capnone__full__cpu__s{seed}__0000000{seed}"
    run.mkdir(parents=True)
    cfg = dict(
        task=task, beta=beta, seed=seed, obs="full", velocity_cap=None, franka_target=None, preset="cpu", iterations=200
    )
    evaluation = dict(dwell=best_dwell, success_rate=best_success, iteration=100)
    summary = dict(
        task=task,
        beta=beta,
        seed=seed,
        obs="full",
        velocity_cap=None,
        preset="cpu",
        env_steps=15360000,
        wall_s=360.0,
        best=evaluation,
        final=dict(evaluation, dwell=best_dwell / 2),
    )
    (run / "config.json").write_text(json.dumps(cfg))
    (run / "summary.json").write_text(json.dumps(summary))
    # evaluations at iterations 0 (nothing yet), 100 (the best) and 199 (the final: half the best dwell)
    (run / "curves.csv").write_text(
        "iteration,env_steps,mean_return,eval_success_rate,eval_dwell,eval_occupancy\n"
        "0,76800,1.0,0,0,0\n1,153600,1.0,,,\n"
        f"100,7756800,1.0,{best_success},{best_dwell},0.5\n"
        f"199,15360000,1.0,{best_success},{best_dwell / 2},0.25\n"
    )


@pytest.mark.parametrize("folder", ["beta", "no-velocity", "cap", "completeness", "long"])
def test_the_committed_reports_match_their_records(tmp_path, folder):
    # each folder's report command (results/README.md), run on a copy: its tables and CSVs are the committed ones
    shutil.copytree(os.path.join(ROOT, "results", folder), tmp_path / folder)
    if folder == "long":
        assert long_runs.main(["report", "--long-dir", str(tmp_path / folder)]) == 0
    else:
        assert grid_tables.main(["report", folder, "--results-dir", str(tmp_path)]) == 0
    written = sorted(n for n in os.listdir(tmp_path / folder) if n.endswith((".md", ".csv")) and n != "README.md")
    assert written
    for name in written:
        committed = open(os.path.join(ROOT, "results", folder, name)).read()
        assert (tmp_path / folder / name).read_text() == committed, f"results/{folder}/{name}"


def test_synthetic_records_give_mean_and_population_std(tmp_path):
    beta = tmp_path / "results" / "beta"
    dwells, successes = (1.0, 2.0, 6.0), (0.5, 1.0, 1.0)
    for seed, (d, s) in enumerate(zip(dwells, successes)):
        fake_run(beta, seed, d, s)
    fake_run(beta, 0, 9.0, 1.0, beta=0.1)  # another beta: not in the beta = 0 table
    table = rt.render("fig2-beta0", str(tmp_path / "results"))
    rows = [line for line in table.splitlines() if line.startswith("| cartpole")]
    assert len(rows) == 1
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    # by hand: mean 3.00, population std sqrt((4 + 1 + 9) / 3) = 2.16 (the sample std would be 2.65)
    assert np.isclose(np.std(dwells), 2.1602, atol=1e-4)
    assert cells[:4] == ["cartpole", "full", "0", "0 1 2"]
    # paper-cadence best (of the three evaluations: all of them), its success, last-10 median, final, best of all
    assert cells[7] == "3.00 ± 2.16" and cells[8] == "0.833 ± 0.236"
    assert cells[9] == "1.50 ± 1.08"  # the median of 0, d and d / 2
    assert cells[10] == "1.50 ± 1.08" and cells[11] == "3.00 ± 2.16" and cells[12] == "-"  # no test bank recorded
    seeds = rt.render("fig2-beta0-seeds", str(tmp_path / "results"))
    assert "| cartpole | 1.00 / 0.500 | 2.00 / 1.000 | 6.00 / 1.000 |" in seeds
    over = rt.render("fig2-beta", str(tmp_path / "results"))
    assert "| cartpole | full | 0.1 | 0 |" in over and "| cartpole | full | 0 |" not in over


def outside_blocks(text: str) -> str:
    return re.sub(r"(<!-- BEGIN GENERATED: (\S+) -->).*?(<!-- END GENERATED: \2 -->)", r"\1\3", text, flags=re.S)


def test_a_changed_number_is_detected_and_rewritten(tmp_path, capsys):
    copies = {}
    for which in ("reference", "changed"):
        (tmp_path / which).mkdir()
        copies[which] = [str(tmp_path / which / os.path.basename(p)) for p in FILES]
        for src, dst in zip(FILES, copies[which]):
            shutil.copy(src, dst)
    original = open(FILES[0]).read()
    body = block_text(original, "fig3")
    m = re.search(r"\d+\.\d\d ± \d+\.\d\d", body)
    changed = body[: m.start()] + "9" + body[m.start() + 1 :]
    assert changed != body
    with open(copies["changed"][0], "w") as f:
        f.write(original.replace(body, changed))
    assert rt.main(["--check", "--files", *copies["changed"]]) == 1
    assert "RESULTS.md: block fig3 differs from the records" in capsys.readouterr().out
    # rewriting puts the records' number back and touches nothing outside the blocks
    assert rt.main(["--files", *copies["reference"]]) == 0
    assert rt.main(["--files", *copies["changed"]]) == 0
    for ref, new, src in zip(copies["reference"], copies["changed"], FILES):
        assert open(new).read() == open(ref).read()
        assert outside_blocks(open(new).read()) == outside_blocks(open(src).read())
    assert rt.main(["--check", "--files", *copies["changed"]]) == 0


@pytest.mark.parametrize(
    "text, message",
    [
        ("<!-- BEGIN GENERATED: nonsense -->\n<!-- END GENERATED: nonsense -->\n", "unknown block 'nonsense'"),
        ("<!-- BEGIN GENERATED: fig3 -->\n", "has no END marker"),
    ],
)
def test_bad_markers_are_one_line_errors(tmp_path, capsys, text, message):
    path = tmp_path / "RESULTS.md"
    path.write_text(text)
    assert rt.main(["--check", "--files", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert path.read_text() == text


def test_missing_records_are_a_one_line_error(tmp_path, capsys):
    assert rt.main(["--print", "fig3", "--results-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no records" in err[0]


def test_sign_test_bootstrap_and_proportion_interval_by_hand():
    assert rt.sign_test_p(3, 0) == 0.25  # 2 / 2**3
    assert rt.sign_test_p(8, 0) == 2 / 256
    assert rt.sign_test_p(2, 1) == 1.0  # 2 (1 + 3) / 8, capped at 1
    assert rt.sign_test_p(7, 1) == 2 * (1 + 8) / 256
    assert rt.sign_test_p(0, 0) == 1.0
    assert rt.bootstrap_interval([2.0, 2.0, 2.0]) == (2.0, 2.0)  # no spread: the interval is the point
    lo, hi = rt.bootstrap_interval([-1.0, 0.0, 1.0, 2.0])
    assert -1.0 <= lo < 0.5 < hi <= 2.0  # about the mean 0.5, inside the range of the differences
    # Clopper-Pearson: k = n gives [(alpha/2)^(1/n), 1]; k = 0 gives [0, 1 - (alpha/2)^(1/n)]
    lo, hi = rt.proportion_interval(3, 3)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 3))
    lo, hi = rt.proportion_interval(0, 5)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 5))
    assert rt.k_of_n(5, 5) == "5 of 5 [0.48, 1.00]"


def test_paired_comparison_counts_ups_downs_and_ties_by_seed():
    a, b = {0: 5.0, 1: 3.0, 2: 1.0, 42: 9.0}, {0: 4.0, 1: 3.0, 2: 2.0, 7: 0.0}  # seeds 42 and 7: unpaired
    text = rt.paired_brief(a, b)
    assert text.startswith("+0.00 s [") and "1 up / 1 down of 3" in text and text.endswith("p = 1")
    with pytest.raises(rt.ConfigError):
        rt.paired_brief({0: 1.0}, {1: 1.0})


def test_reproduction_rule_and_its_words():
    assert rt.meets_rule(dict(success_rate=0.9, dwell=5.0)) and not rt.meets_rule(None)
    assert not rt.meets_rule(dict(success_rate=0.89, dwell=9.0)) and not rt.meets_rule(dict(success_rate=1, dwell=4.9))
    assert [rt.verdict_word(k, 3) for k in (0, 1, 3)] == ["no", "partly", "yes"]
    tallied = rt.rule_tally([dict(success_rate=1.0, dwell=6.0), None, dict(success_rate=1.0, dwell=1.0)])
    assert tallied == "1 of 3 [0.01, 0.91]"


def test_the_double_cart_reading_follows_each_runs_standing():
    cfg = lambda seed: dict(task="double_cartpole", beta=0.0, obs="full", seed=seed, stop_success=0.9, stop_dwell=5.0)  # noqa: E731
    test_bank = dict(success_rate=1.0, dwell=5.5)

    def run(seed, dwells, summary):  # an evaluation every 10 iterations of 128 envs x 600 steps
        evals = [
            dict(success_rate=1.0, dwell=d, occupancy=0.5, iteration=10 * i, env_steps=76800 * (10 * i + 1))
            for i, d in enumerate(dwells)
        ]
        return dict(cfg=cfg(seed), evals=evals, summary=summary, stats=run_statistics(evals), test=test_bank)

    stopped = run(0, [1.0, 6.0], dict(stop_rule_met=True))  # ended at its first evaluation over the thresholds
    held = run(1, [1.0, 6.0] + [6.0] * 10, dict(stop_rule_met=True))  # continued: the median of the last 10 meets it
    spent = run(2, [1.0, 6.0] + [1.0] * 10, dict(stop_rule_met=False))  # continued to its budget
    going = run(3, [1.0, 6.0, 1.0], None)  # continuing, no summary yet
    text = rt.double_cart_reading([stopped, held, spent, going])
    assert text.startswith("The double cart run at β = 0 of seed 0 ended at the first evaluation over")
    assert "gives 5.50 s on the held-out test bank, and the median of its last 10 evaluations is 3.50 s" in text
    two = rt.double_cart_reading([stopped, run(4, [1.0, 1.0, 6.0], dict(stop_rule_met=True))])
    assert two.startswith("The double cart runs at β = 0 of seeds 0, 4 ended") and "evaluations is 1.00-3.50 s" in two
    assert (
        "Seed 1, continued under the median rule: stopping rule met at iteration 110 (9M steps), last-10 median (what "
        "the rule reads) 1.000 / 6.00 s; best.pt on the test bank 1.000 / 5.50 s." in text
    )
    assert "Seed 2, continued under the median rule: budget spent at iteration 110 (9M steps), last" in text
    assert "Seed 3, continued under the median rule: in progress at iteration 20" in text
    assert "single-evaluation" not in rt.double_cart_reading([held])  # none stopped at one evaluation: no such sentence
    assert "is the figure not selected on" in text and "not selected" not in rt.double_cart_reading([stopped, spent])


def test_the_findings_follow_the_counts(monkeypatch):
    rec = rt.Records(os.path.join(ROOT, "results"))
    text = rt.findings(rec)
    assert text.startswith(
        "**What was found**, at 0.3-1.0 % of the paper's samples"
    )  # 15.4M of 5.65G ... 38.4M of 3.69G
    assert "stabilizes Pendubot, Cartpole, the Quadcopter and the Humanoid in most seeds" in text
    assert rt.listing(["a"]) == "a" and rt.listing(["a", "b", "c"], "or") == "a, b or c"
    # the humanoid meeting the rule in 1 of 3 seeds, Cartpole in none: the words follow
    tally = rt.tally
    counts = {"humanoid": (1, 3), "cartpole": (0, 5)}

    def fake_tally(runs):
        task = next(iter(runs.values()))["task"] if runs else None
        k, n, words = tally(runs)
        return (*counts.get(task, (k, n)), words)

    monkeypatch.setattr(rt, "tally", fake_tally)
    text = rt.findings(rec)
    assert (
        "stabilizes Pendubot and the Quadcopter in most seeds, the Humanoid in some, but not Acrobot (also not " in text
    )
    assert "longer budget), Cartpole or Franka (its success rate is under 0.9, as the paper's is); the double" in text


def test_fig6_reports_the_grids_other_betas_beside_its_verdict_where_two_seeds_pair(monkeypatch):
    dwell = {  # (beta, target) -> seed -> dwell; Full beats Partial at the paper's betas, not at 0.01
        (0.0, "full"): {0: 9.0, 1: 8.0},
        (0.0, "partial"): {0: 4.0, 1: 5.0},
        (1e-3, "full"): {0: 9.0, 1: 8.0},
        (1e-3, "partial"): {0: 6.0, 1: 7.0},
        (0.01, "full"): {0: 7.0, 1: 9.0},
        (0.01, "partial"): {0: 9.0, 1: 11.0},
        (0.1, "full"): {0: 5.0, 1: 5.0},
        (0.1, "partial"): {0: 1.0},  # one pair only: left out
    }
    monkeypatch.setattr(rt, "runs_at", lambda rec, task, beta, target=None: dwell.get((beta, target), {}))
    monkeypatch.setattr(rt, "dwells", lambda runs: runs)
    monkeypatch.setattr(rt, "tally", lambda runs: (0, 2, "0 of 2"))
    assessment = rt.completeness(None)
    assert assessment.verdict.startswith(
        "Full above Partial in 2 of 2 at β = 0; Full above Partial in 2 of 2 at β = 0.001"
    )
    assert "β = 0.01" not in assessment.verdict and "β = 0.1" not in assessment.detail
    assert "the grid's other β" in assessment.detail
    rows = rt.contrast_table(assessment.contrasts).splitlines()[2:]
    assert [r.split(" | ")[1] for r in rows] == [
        "Full against Partial at β = 0",
        "Full against Partial at β = 0.001",
        "Full against Partial at β = 0.01 (not in the verdict)",
    ]  # β = 0.1 (one pair) left out
    assert rows[2].endswith("| −2.00 s | [−2.00, −2.00] | 0 / 2 of 2 | 0.5 |")


def test_long_contrasts_pair_the_last_10_median_at_the_budget_both_runs_reached():
    def run(seed, dwells):
        evals = [dict(iteration=10 * i, dwell=d, success_rate=1.0, occupancy=0.5) for i, d in enumerate(dwells)]
        return dict(cfg=dict(seed=seed), evals=evals)

    short = run(0, [1.0] * 12)  # to iteration 110
    long_ = run(0, [0.0] * 12 + [9.0] * 20)  # to 310, far better after 110
    mine, theirs = rt.last10_at_common([short, run(7, [1.0])], {0: long_})  # seed 7 has no β = 0 run: left out
    assert mine == {0: 1.0} and theirs == {0: 0.0}  # β = 0 read at iteration 110, not at its own end


def test_long_contrasts_pair_the_iteration_at_which_the_rule_ended_both_runs():
    cfg = lambda seed: dict(seed=seed, stop_success=0.9, stop_dwell=5.0)  # noqa: E731

    def run(seed, dwells, ended):
        evals = [dict(iteration=10 * i, dwell=d, success_rate=1.0, occupancy=0.5) for i, d in enumerate(dwells)]
        return dict(cfg=cfg(seed), evals=evals, summary=dict(stop_rule_met=ended))

    early, late = run(0, [1.0] * 2 + [6.0] * 10, True), run(0, [1.0] * 20 + [6.0] * 10, True)  # ended at 110, 290
    assert rt.rule_met_pairing([early], [late]).startswith(
        "the iteration at which the stopping rule ended it: −180.00 iterations"
    )
    assert rt.rule_met_pairing([run(0, [1.0] * 12, False)], [late]) == ""  # its budget ran out first: no pair


def test_readme_verdict_cells_and_no_history_words():
    readme = open(os.path.join(ROOT, "README.md")).read()
    for row in block_text(readme, "verdict").splitlines():
        cells = re.split(r"(?<!\\)\|", row)[1:-1]
        assert all(len(c.strip()) <= rt.README_CELL for c in cells), row[:80]
    docs = [os.path.join(ROOT, "docs", n) for n in os.listdir(os.path.join(ROOT, "docs")) if n.endswith(".md")]
    code = [os.path.join(d, n) for d in (ROOT, *(os.path.join(ROOT, f) for f in PACKAGES)) for n in os.listdir(d)]
    code = [p for p in code if p.endswith(".py") and os.path.basename(p) != "test_results_tables.py"]
    for path in [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "RESULTS.md"), *docs, *code]:
        text = open(path).read()
        for word in (r"\bsession\b", r"\bissue \d+", r"\b(the|this) issue\b", r"earlier machine"):
            assert not re.search(word, text, re.I), f"{os.path.basename(path)}: {word}"


def test_peer_table_puts_each_implementation_beside_the_others_and_names_the_cells_not_run(tmp_path):
    def summary(folder, seed, dwell, success, beta=0.0):
        run = tmp_path / folder / f"cartpole__beta{beta:g}__s{seed}"
        run.mkdir(parents=True)
        stat = dict(dwell=dwell, success_rate=success, occupancy=0.5)
        record = dict(task="cartpole", beta=beta, seed=seed, obs="full", velocity_cap=None, paper_cadence_best=stat)
        record.update(last10_median=dict(stat, dwell=dwell - 1), paper_cadence_best_test=dict(stat, dwell=dwell + 1))
        (run / "summary.json").write_text(json.dumps(record))

    for seed, dwell in ((0, 6.0), (1, 4.0), (2, 8.0)):
        summary("release/beta", seed, dwell, 1.0)
    summary("release/beta", 42, 0.0, 0.0)  # not one of the table's seeds
    summary("peers/rsl_rl", 0, 5.5, 0.95)
    summary("peers/rsl_rl", 1, 5.5, 0.85)
    text = rt.peers_block(rt.Records(str(tmp_path)))
    rows = [line for line in text.splitlines() if line.startswith("| cartpole | 0 |")]
    assert rows[0] == (
        "| cartpole | 0 | ppo_stabilize | 2 of 3 [0.09, 0.99] | 6.00 ± 1.63 s / 1.00 ± 0.00 | 5.00 ± 1.63 s | "
        "7.00 ± 1.63 s | 0 1 2 |"
    )
    assert rows[1].startswith("| cartpole | 0 | rsl_rl | 1 of 2 [0.01, 0.99] | 5.50 ± 0.00 s / 0.90 ± 0.05 |")
    missing = "rsl_rl cartpole β = 0 seed 2; sb3 cartpole β = 0 seeds 0 1 2; ppo_stabilize cartpole β = 1 seeds 0 1 2;"
    assert len(rows) == 2 and f"Not run yet: {missing}" in text


def test_a_run_its_stopping_rule_ended_is_held_only_over_its_window_past_the_stop(tmp_path):
    def evaluation(it, dwell):
        return dict(iteration=it, dwell=dwell, success_rate=1.0, occupancy=0.5)

    good = evaluation(10, 6.0)
    run = dict(name="dc_s0", summary=dict(stop_rule_met=True), final_test=good)
    run["stats"] = dict(paper_cadence_best=good, last10_median=good)  # what the stop read: not the hold
    rec = rt.Records(str(tmp_path))
    assert rt.holds(run, rec) is None and rt.held_word([run], rec) == "reaches the set, hold not measured yet"
    folder = tmp_path / "long" / "hold_window" / "dc_s0"
    folder.mkdir(parents=True)
    (folder / "window.json").write_text(json.dumps(dict(first=11, last=30, stop=10, window=20)))
    (folder / "eval.jsonl").write_text("".join(json.dumps(evaluation(i, 4.0)) + "\n" for i in (20, 30)))
    (folder / "test_bank.jsonl").write_text("".join(json.dumps(evaluation(i, 6.0)) + "\n" for i in (20, 30)))
    assert rt.holds(run, rec) is False  # the window's median on the selection bank, 4 s, misses the rule
    assert rt.held_word([run], rec) == "reaches the set, not held"
    assert "0 of 1 held" in rt.short_tally([run], rec)
    unstopped = dict(run, name="other", summary=dict(stop_rule_met=False))  # no stopping rule: its last-10 median
    assert rt.holds(unstopped, rec) is True


def test_humanoid_stays_lists_each_humanoid_record_once_and_what_is_not_rerun(tmp_path):
    def run(folder, name, file, seed):
        path = tmp_path / folder / name
        path.mkdir(parents=True)
        (path / "config.json").write_text(json.dumps(dict(task="humanoid", seed=seed, iterations=500)))
        (path / file).write_text("iteration,wall_s,mean_return\n0,1.0,-222.014\n")

    assert rt.humanoid_stays_block(rt.Records(str(tmp_path))) == "Not rerun yet.\n"
    full, blind = "humanoid__beta0__capnone__full__cpu__s0__aa", "humanoid__beta0__capnone__no-velocity__cpu__s0__bb"
    run("beta", full, "curves.csv", 0)
    run("no-velocity", full, "curves.csv", 0)  # Fig. 3's with-velocity side: Fig. 2's record again
    run("no-velocity", blind, "curves.csv", 0)
    run("beta", "cartpole__beta0__capnone__full__cpu__s0__cc", "curves.csv", 0)
    run("release/humanoid_stays", "humanoid__beta0__capnone__full__cpu__s0__dd", "metrics.csv", 0)
    text = rt.humanoid_stays_block(rt.Records(str(tmp_path)))
    assert text.count(f"| `{full}` | 1 | agrees |") == 1 and f"Not rerun yet: `{blind}`." in text
    assert "cartpole" not in text and "1 of 1 rerun records agree to rtol 1e-05" in text


def test_the_peer_reading_says_where_each_implementation_meets_the_rule_in_some_seed():
    def runs(*dwells):
        return {seed: dict(paper_cadence_best=dict(dwell=d, success_rate=1.0)) for seed, d in enumerate(dwells)}

    cells = {
        "ppo_stabilize": {("cartpole", 0.0): runs(6, 0, 0), ("pendubot", 0.0): runs(0, 5, 0)},
        "rsl_rl": {("cartpole", 0.0): runs(7, 0, 0), ("pendubot", 0.0): runs(0, 0, 0)},
        "sb3": {("cartpole", 0.0): runs(0, 0, 0), ("pendubot", 0.0): runs(0, 0, 0)},
    }
    for lib in cells:
        cells[lib].update({(t, 1.0): runs(0, 0, 0) for t in ("cartpole", "pendubot")})
    assert rt.peer_reading(cells) == (
        "Reading, where each PPO meets the rule at the paper-cadence best: At β = 0: ppo_stabilize in at least one "
        "seed of every task; rsl_rl in at least one seed of cartpole only; sb3 in no seed of any task. "
        "At β = 1: ppo_stabilize, rsl_rl and sb3 in no seed of any task."
    )


def test_last_bits_names_the_first_number_to_differ(tmp_path):
    assert rt.last_bits_block(rt.Records(str(tmp_path))) == "Not measured yet.\n"
    for threads, loss in ((1, "0.00139959"), (2, "0.00139915")):
        for task in ("acrobot", "cartpole"):
            run = tmp_path / "flip" / "last_bits" / f"threads{threads}" / f"{task}__beta0__s0__aa"
            run.mkdir(parents=True)
            (run / "config.json").write_text(json.dumps(dict(task=task, iterations=10)))
            same = "0.00139959" if task == "cartpole" else loss  # cartpole: two threads change no bit
            (run / "metrics.csv").write_text(f"iteration,sps,mean_return,policy_loss\n0,{threads},-3.5,{same}\n")
    text = rt.last_bits_block(rt.Records(str(tmp_path)))
    assert "| `acrobot__beta0__s0__aa` | 1 | parts | 0, `policy_loss` (0.00139959 vs 0.00139915) | 3.1e-04" in text
    assert "| `cartpole__beta0__s0__aa` | 1 | agrees |" in text
    assert "In 1 of 2 tasks the first number to differ is `policy_loss`" in text
