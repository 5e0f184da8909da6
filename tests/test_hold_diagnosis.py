"""analysis/hold_diagnosis.py: its visit and condition bookkeeping on hand-made trajectories, the state read back from
an observation, and a smoke run on the committed tiny pendubot run."""

import json
import math
import os

import numpy as np
import pytest

import ppo_stabilize as ps
from analysis import hold_diagnosis as hd
from stabilize_utils.arrays import PhysState

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

TINY_RUN = os.path.join(
    ROOT, "tests", "fixtures", "long_tiny", "pendubot__beta0__capnone__full__cpu-long__s0__4348b647"
)


def test_visits_lists_each_run_of_steps_inside_per_trajectory_in_time_order():
    inside = np.array([[0, 1, 0], [1, 1, 0], [1, 0, 0], [0, 0, 0], [1, 1, 0]], dtype=bool)  # (T=5, N=3)
    trajectory, start, length = hd.visits(inside)
    assert trajectory.tolist() == [0, 0, 1, 1]
    assert start.tolist() == [1, 4, 0, 4]
    assert length.tolist() == [2, 1, 2, 1]


def test_full_turns_counts_net_turns_not_swings():
    t = np.linspace(0.0, 1.0, 400)[:, None]
    turning = ps.wrap_angle(4.5 * math.pi * t)  # 2.25 turns, observed wrapped
    swinging = 3.0 * np.sin(20 * t)  # back and forth across +-pi, never a whole turn net
    assert hd.full_turns(np.concatenate([turning, -turning, swinging], axis=1)).tolist() == [2, 2, 0]


@pytest.mark.parametrize("task_name", ["acrobot", "double_cartpole"])
def test_state_of_observation_inverts_the_full_observation(task_name):
    task = ps.TASKS[task_name]
    rng = np.random.default_rng(0)
    qpos = rng.uniform(-3.0, 3.0, size=(5, task.hinge_dofs[-1] + 1))
    qvel = rng.uniform(-2.0, 2.0, size=qpos.shape)
    obs = task.observe(PhysState(qpos, qvel, np.zeros((5, 0)), np.zeros((5, 0))), True)
    back_qpos, back_qvel = hd.state_of_observation(task, obs)
    np.testing.assert_allclose(back_qpos, qpos, atol=1e-12)
    np.testing.assert_array_equal(back_qvel, qvel)


def test_diagnose_on_hand_made_acrobot_trajectories():
    task, dt = ps.TASKS["acrobot"], 0.1
    T = 6
    qpos = np.zeros((T, 2, 2))
    qvel = np.zeros((T, 2, 2))
    qpos[:, 0] = [0.10, -0.05]  # trajectory 0 upright (absolute angles 0.10, 0.05) all along ...
    qvel[:, 0, 1] = [0.1, 0.1, 0.7, 0.1, 0.1, 0.1]  # ... with its elbow too fast at step 2
    qpos[:, 1] = [math.pi, 0.0]  # trajectory 1 hangs
    qpos[4, 1] = [0.0, 0.0]  # ... but for one step upright and still
    qvel[4, 1] = 0.0
    qvel[[0, 1, 2, 3, 5], 1, 0] = 2.0
    inside = hd.condition_table(task, qpos, qvel).all(axis=-1)
    assert inside[:, 0].tolist() == [1, 1, 0, 1, 1, 1] and inside[:, 1].tolist() == [0, 0, 0, 0, 1, 0]
    d = hd.diagnose(task, qpos, qvel, inside, np.ones((T, 2), dtype=bool), dt)
    assert d["success_rate"] == 1.0 and d["dwell"] == pytest.approx(dt * (3 + 1) / 2)
    assert d["occupancy"] == pytest.approx(6 / 12)
    assert d["upright_share"] == pytest.approx(7 / 12) and d["upright_dwell"] == pytest.approx(dt * (6 + 1) / 2)
    assert d["inside_share_of_upright"] == pytest.approx(6 / 7)
    assert d["first_entry_s"] == pytest.approx(dt * (1 + 5) / 2)  # steps 0 and 4: times 1 and 5 dt
    assert d["longest_visit_start_s"] == pytest.approx(dt * (4 + 5) / 2)  # steps 3 and 4
    assert d["inside_at_end"] == 0.5
    assert d["visits_per_trajectory"] == 1.5 and d["mean_visit_s"] == pytest.approx(dt * (2 + 3 + 1) / 3)
    # two visits end: trajectory 0's at step 2 (elbow only), trajectory 1's at step 5 (hanging again, theta1' = 2)
    assert d["visits_ended"] == 2 and d["ends_with_angles_inside"] == 0.5
    assert d["end_fails_theta1"] == 0.5 and d["end_fails_theta2a"] == 0.5
    assert d["end_fails_dtheta1"] == 0.5 and d["end_fails_dtheta2"] == 0.5
    assert d["median_abs_dtheta2_upright_outside"] == pytest.approx(0.7)  # the one upright step outside C
    assert d["mean_full_turns_link1"] == 0.0
    with pytest.raises(AssertionError):  # the env's C must be the conditions' conjunction
        hd.diagnose(task, qpos, qvel, ~inside, np.ones((T, 2), dtype=bool), dt)


def test_a_replay_of_the_tiny_run_equals_its_eval_jsonl_and_writes_the_table(tmp_path, capsys):
    out = tmp_path / "out"
    assert hd.main(["--runs", TINY_RUN, "--out", str(out)]) == 0
    rows = json.loads((out / "hold_diagnosis.json").read_text())
    assert [(r["checkpoint"], r["iteration"]) for r in rows] == [("best.pt", 0), ("model_1.pt", 1)]
    assert all(r["equals_eval_jsonl"] for r in rows)
    table = (out / "table.md").read_text().splitlines()
    assert len(table) == 4 and table[2].startswith(
        "| pendubot__beta0__capnone__full__cpu-long__s0__4348b647 | best.pt |"
    )
    assert "eval.jsonl identical" in capsys.readouterr().out


def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert hd.main(["--runs", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error: --runs ")
    assert hd.main(["--runs", TINY_RUN, "--threads", "0", "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == "error: --threads 0: must be at least 1"
    assert not out.exists()
