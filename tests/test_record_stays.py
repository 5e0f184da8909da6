"""analysis/record_stays.py on synthetic records: a rerun that agrees to curves.csv's rounding stays, one that
parts is named with its first parting; configs must agree but for iterations; bad input exits 2."""

import json
import os
import subprocess
import sys

from analysis import record_stays

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEADER = "iteration,env_steps,wall_s,mean_return,eval_dwell\n"


def run(folder, name, rows, cfg=None):
    path = folder / name
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps(cfg or dict(task="humanoid", seed=0, iterations=500)))
    return path


def test_a_rerun_within_rounding_stays_and_one_that_parts_is_made_again(tmp_path, capsys):
    records, reruns = tmp_path / "records", tmp_path / "reruns"
    kept = run(records, "humanoid__beta0__capnone__full__cpu__s0__aaaa", None)
    (kept / "curves.csv").write_text(HEADER + "0,100,6.3,-222.014,0\n1,200,34.2,-224.89,\n2,300,40,-230.5,\n")
    again = run(records, "humanoid__beta1__capnone__full__cpu__s0__bbbb", None)
    (again / "curves.csv").write_text(HEADER + "0,100,6.3,-222.014,0\n1,200,34.2,-224.89,\n")
    short = dict(task="humanoid", seed=0, iterations=2, stop_dwell=None)
    r0 = run(reruns, "humanoid__beta0__capnone__full__cpu__s0__cccc", None, short)
    # 6-digit rounding of the record: -222.0141 and -224.8904 agree to 1e-5; wall_s and the empty eval cell are skipped
    (r0 / "metrics.csv").write_text(HEADER + "0,100,9.9,-222.0141,0\n1,200,50.0,-224.8904,3.5\n")
    r1 = run(reruns, "humanoid__beta1__capnone__full__cpu__s0__dddd", None, short)
    (r1 / "metrics.csv").write_text(HEADER + "0,100,6.3,-222.014,0\n1,200,34.2,-224.95,\n")  # 2.7e-4 apart
    out = tmp_path / "table.md"
    argv = ["--records", str(kept), str(again), str(records / "humanoid__beta10__x__s0__eeee")]
    (records / "humanoid__beta10__x__s0__eeee").mkdir()
    assert record_stays.main(["report"] + argv + ["--reruns", str(reruns), "--out", str(out)]) == 0
    table = out.read_text()
    assert "| `humanoid__beta0__capnone__full__cpu__s0__aaaa` | 2 | agrees | | |" in table
    parted = "| 2 | parts | 1, `mean_return` (-224.89 vs -224.95) | 2.7e-04 (`mean_return`) |"  # 0.06 / 224.95
    assert f"| `humanoid__beta1__capnone__full__cpu__s0__bbbb` {parted}" in table
    assert "Not rerun yet: `humanoid__beta10__x__s0__eeee`." in table and "Reruns: not recorded." in table
    assert "1 of 2 rerun records agree to rtol 1e-05" in table
    assert "did not write: stop_dwell." in table
    assert not (tmp_path / "table.md.tmp").exists()


def test_a_rerun_of_another_config_or_bad_input_is_a_one_line_error(tmp_path, capsys):
    records, reruns = tmp_path / "records", tmp_path / "reruns"
    rec = run(records, "humanoid__s0__aaaa", None)
    (rec / "curves.csv").write_text(HEADER + "0,100,6.3,-222.014,0\n")
    other = run(reruns, "humanoid__s0__bbbb", None, dict(task="humanoid", seed=1, iterations=20))
    (other / "metrics.csv").write_text(HEADER + "0,100,6.3,-222.014,0\n")
    for argv, start in [
        (["--records", str(rec), "--reruns", str(reruns)], "error: "),  # seed differs
        (["--records", str(rec), "--reruns", str(tmp_path / "nope")], "error: --reruns"),
        (["--records", str(rec), "--reruns", str(reruns), "--rtol", "-1"], "error: --rtol -1"),
    ]:
        assert record_stays.main(["report"] + argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith(start), err
        assert "--reruns" in err or "--rtol" in err or err.endswith("differs from " + str(rec) + "'s in seed")


def test_rerun_makes_each_record_not_yet_rerun_with_the_trees_ppo_stabilize(tmp_path, capsys):
    tree, records, runs = tmp_path / "release", tmp_path / "records", tmp_path / "runs"
    tree.mkdir()
    # a stand-in for the release's ppo_stabilize.py: records its command line as a finished run of the point
    (tree / "ppo_stabilize.py").write_text(
        "import json, os, sys\n"
        "runs = sys.argv[sys.argv.index('--runs-dir') + 1]\n"
        "seed = sys.argv[sys.argv.index('--seed') + 1]\n"
        "os.makedirs(os.path.join(runs, f'franka_partial__s{seed}__ffff'))\n"
        "open(os.path.join(runs, f'franka_partial__s{seed}__ffff', 'summary.json'), 'w').write(json.dumps(sys.argv))\n"
    )
    cfg = dict(task="franka", franka_target="partial", beta=0.01, velocity_cap=4.0, obs="full", preset="cpu", seed=0)
    first = run(records, "franka_partial__s0__aaaa", None, cfg)
    second = run(records, "franka_partial__s1__bbbb", None, dict(cfg, seed=1, velocity_cap=None))
    argv = ["rerun", "--records", str(first), str(second), "--tree", str(tree), "--runs-dir", str(runs)]
    assert record_stays.main(argv) == 0
    made = json.loads((runs / "franka_partial__s0__ffff" / "summary.json").read_text())
    assert made[1:] == [
        "--task", "franka", "--beta", "0.01", "--obs", "full", "--franka-target", "partial", "--velocity-cap", "4",
        "--preset", "cpu", "--seed", "0", "--iterations", "20",
        "--runs-dir", str(runs), "--sim-threads", "1", "--torch-threads", "1", "--no-progress",
    ]  # fmt: skip
    assert "--velocity-cap" not in json.loads((runs / "franka_partial__s1__ffff" / "summary.json").read_text())
    capsys.readouterr()
    assert record_stays.main(argv) == 0  # run again: both made already, nothing is run
    assert capsys.readouterr().out.count("made already") == 2
    assert record_stays.main(["rerun", "--records", str(first), "--tree", str(records)]) == 2
    assert "no ppo_stabilize.py" in capsys.readouterr().err


def test_last_bits_script_compares_one_and_two_threads_at_smoke_size(tmp_path):
    env = dict(os.environ, TASKS="cartpole", RUNS=str(tmp_path), EXTRA="--num-envs 4 --num-steps 8 --eval-bank-size 2")
    env["PYTHON"] = sys.executable
    subprocess.run(["bash", os.path.join(ROOT, "scripts", "last_bits.sh")], env=env, check=True, timeout=300)
    table = (tmp_path / "table.md").read_text()
    assert table.count("| `cartpole__beta0__capnone__full__cpu__s0__") == 1
    assert "1 of 1 rerun records agree" in table or "0 of 1 rerun records agree" in table
