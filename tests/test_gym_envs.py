"""stabilize_envs.py: every task builds through gymnasium.make_vec and gymnasium.make, the single env passes
gymnasium's env checker and follows its Env API (one truncation, by TimeLimit, no autoreset), and score_policy
reproduces eq. 7 as training recorded it (eval.jsonl, summary.json's final_test)."""

import json
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import ppo_stabilize as ps
import stabilize_envs as se

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY_RUN = os.path.join(
    ROOT, "tests", "fixtures", "long_tiny", "pendubot__beta0__capnone__full__cpu-long__s0__4348b647"
)
ACROBOT_RUN = os.path.join(ROOT, "results", "long", "acrobot__beta0__capnone__full__cpu-long__s1__090f151f")
EQ7 = ("success_rate", "dwell", "occupancy")


def unexpected_warnings(caught) -> list:
    """Warnings other than the checker's note on the unbounded Box observation space (the tasks' observations are
    unbounded by design)."""
    return [str(w.message) for w in caught if "infinity" not in str(w.message)]


@pytest.mark.parametrize("name", list(se.ENV_IDS))
def test_make_vec_and_make_build_every_task_and_check_env_passes(name):
    env_id, row = se.ENV_IDS[name], ps.TASKS[name]
    envs = gym.make_vec(env_id, num_envs=3, beta=0.5, velocity_cap=2.0, seed=1, sim_threads=1)
    assert isinstance(envs, ps.StabilizeVecEnv) and envs.task.name == name and envs.beta == 0.5
    obs, _ = envs.reset(seed=1)
    assert obs.shape == (3, envs.single_observation_space.shape[0]) and obs.dtype == np.float32
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert obs.shape[0] == reward.shape[0] == terminated.shape[0] == truncated.shape[0] == 3
    # Table 1, eq. 3: the reward is r0 - beta * min(e_v, c) (the humanoid's falls aside)
    expected = info["r0"] - 0.5 * np.minimum(info["e_v"], 2.0)
    np.testing.assert_allclose(reward[~terminated], expected[~terminated], rtol=1e-6, atol=1e-6)
    envs.close()

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        assert env.spec.max_episode_steps == row.episode_steps
        assert env.observation_space == envs.single_observation_space and env.action_space == envs.single_action_space
        check_env(env.unwrapped)
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())  # through the passive checker
    assert unexpected_warnings(caught) == []
    assert obs in env.observation_space and isinstance(reward, float)
    assert {"r0", "e_v", "success", "diverged"} <= set(info) and isinstance(info["success"], bool)
    env.close()


def test_observation_modes_and_franka_targets():
    for name in ("cartpole", "quadcopter"):
        full, blind = (gym.make(se.ENV_IDS[name], obs=obs) for obs in ps.OBS_MODES)
        assert blind.observation_space.shape[0] < full.observation_space.shape[0]
    full, partial = (
        gym.make_vec(se.ENV_IDS["franka"], num_envs=2, franka_target=t, seed=4) for t in ("full", "partial")
    )
    assert full.task is ps.FRANKA_TARGETS["full"] and partial.task is ps.FRANKA_TARGETS["partial"]
    for envs in (full, partial):
        envs.reset(seed=4)
    action = np.zeros((2, 7), dtype=np.float32)
    (_, _, _, _, info_full), (_, _, _, _, info_partial) = full.step(action), partial.step(action)
    assert not np.allclose(info_full["r0"], info_partial["r0"])  # Fig. 6: the two r0 differ, the states do not
    assert set(info_full["success_parts"]) == {"P_pR", "P_v"}


def test_single_env_is_the_one_env_vector_env():
    env = gym.make(se.ENV_IDS["pendubot"], beta=1.0, velocity_cap=4.0)
    envs = gym.make_vec(se.ENV_IDS["pendubot"], num_envs=1, beta=1.0, velocity_cap=4.0, seed=7)
    obs, _ = env.reset(seed=7)
    obs_vec, _ = envs.reset(seed=7)
    np.testing.assert_array_equal(obs, obs_vec[0])
    action = np.array([0.3], dtype=np.float32)
    for _ in range(5):
        obs, reward, *_ = env.step(action)
        obs_vec, reward_vec, *_ = envs.step(action[None])
    np.testing.assert_array_equal(obs, obs_vec[0])
    assert reward == reward_vec[0]


def test_single_env_truncates_once_by_time_limit_and_never_resets_itself():
    env = gym.make(se.ENV_IDS["cartpole"])
    episode = env.spec.max_episode_steps
    env.reset(seed=0)
    action = np.zeros(1, dtype=np.float32)
    for t in range(1, episode + 1):
        obs, _, terminated, truncated, _ = env.step(action)
        assert not terminated and truncated == (t == episode)
    np.testing.assert_array_equal(obs, env.unwrapped.vec.observe()[0])  # the last state, not a reset one
    # a longer time limit: the inner env's own time-out (the task's 600 steps) does not cut the episode
    longer = gym.make(se.ENV_IDS["cartpole"], max_episode_steps=episode + 5)
    longer.reset(seed=0)
    ends = [t for t in range(1, episode + 6) if longer.step(action)[3]]
    assert ends == [episode + 5]


def test_single_env_ends_on_a_fall_and_asks_for_reset():
    env = gym.make(se.ENV_IDS["humanoid"])
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(env.spec.max_episode_steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert terminated and not truncated and obs[0] < ps.HUMANOID_FALL_HEIGHT  # obs[0]: torso height; not reset
    assert reward == pytest.approx(ps.TASKS["humanoid"].fall_reward_rate / (1 - 0.99))  # a fall's reward
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(env.action_space.sample())
    assert env.reset(seed=0)[0] in env.observation_space


def test_vector_env_truncates_and_autoresets_at_max_episode_steps():
    envs = gym.make_vec(se.ENV_IDS["acrobot"], num_envs=2, max_episode_steps=5, seed=0)
    assert envs.task.episode_steps == 5
    envs.reset(seed=0)
    for t in range(1, 6):
        obs, _, terminated, truncated, info = envs.step(np.zeros((2, 1), dtype=np.float32))
        assert not terminated.any() and truncated.all() == (t == 5)
    assert info["_final_obs"].all() and not np.array_equal(info["final_obs"], obs)  # SAME_STEP: reset inside


def test_make_with_the_module_prefix_from_a_fresh_interpreter():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('stabilize_envs:ZerothOrder/Cartpole-v0', beta=0.1)\n"
        "obs, info = env.reset(seed=0)\n"
        "print(obs.shape, env.step(env.action_space.sample())[1] < 1)\n"
    )
    environ = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=environ, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "(5,) True"


def checkpoint_agent(run_dir: str, checkpoint: str):
    """(config.json, the checkpoint's agent, its iteration), as play.py loads them."""
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    ckpt = torch.load(os.path.join(run_dir, "checkpoints", checkpoint), map_location="cpu", weights_only=False)
    return cfg, ps.agent_from_checkpoint(ckpt, cfg), ckpt["iteration"]


def recorded(run_dir: str, iteration: int) -> dict:
    with open(os.path.join(run_dir, "eval.jsonl")) as f:
        return next(r for r in map(json.loads, f) if r["iteration"] == iteration)


def test_score_policy_equals_eval_jsonl_of_a_tiny_run():
    cfg, agent, iteration = checkpoint_agent(TINY_RUN, "model_1.pt")
    got = se.score_policy(agent.policy_mean, se.ENV_IDS[cfg["task"]], bank_size=cfg["eval_bank_size"])
    line = recorded(TINY_RUN, iteration)
    assert {k: got[k] for k in (*EQ7, "mean_r0", "mean_e_v", "diverged")} == {
        k: line[k] for k in (*EQ7, "mean_r0", "mean_e_v", "diverged")
    }


def test_score_policy_equals_the_selection_and_test_banks_of_a_trained_acrobot():
    cfg, agent, iteration = checkpoint_agent(ACROBOT_RUN, "model_3906.pt")
    with open(os.path.join(ACROBOT_RUN, "summary.json")) as f:
        final_test = json.load(f)["final_test"]
    assert final_test["iteration"] == iteration and final_test["success_rate"] > 0.5  # a policy that succeeds
    kwargs = dict(obs=cfg["obs"], bank_size=cfg["eval_bank_size"], action_clip=cfg["action_clip"])
    selection = se.score_policy(agent, "acrobot", bank="selection", **kwargs)
    assert {k: selection[k] for k in EQ7} == {k: recorded(ACROBOT_RUN, iteration)[k] for k in EQ7}

    def numpy_policy(obs: np.ndarray) -> np.ndarray:  # any callable on numpy observations
        assert isinstance(obs, np.ndarray) and obs.dtype == np.float32
        with torch.no_grad():
            return agent.policy_mean(torch.from_numpy(obs)).numpy()

    test = se.score_policy(numpy_policy, "ZerothOrder/Acrobot-v0", bank="test", **kwargs)
    assert {k: test[k] for k in EQ7} == {k: final_test[k] for k in EQ7}


def test_bad_ids_and_keywords_fail_with_a_clear_error():
    with pytest.raises(gym.error.Error, match="Cartpol"):
        gym.make("ZerothOrder/Cartpol-v0")
    with pytest.raises(TypeError, match="bta"):
        gym.make(se.ENV_IDS["cartpole"], bta=1.0)
    with pytest.raises(TypeError, match="bta"):
        gym.make_vec(se.ENV_IDS["cartpole"], num_envs=2, bta=1.0)
    with pytest.raises(ValueError, match="no-velocity"):
        gym.make_vec(se.ENV_IDS["cartpole"], num_envs=2, obs="partial")
    with pytest.raises(ValueError, match="only for franka"):
        gym.make(se.ENV_IDS["cartpole"], franka_target="partial")
    with pytest.raises(ValueError, match="partial"):
        gym.make(se.ENV_IDS["franka"], franka_target="half")
    with pytest.raises(ValueError, match="beta"):
        gym.make_vec(se.ENV_IDS["cartpole"], num_envs=2, beta=-1.0)
    with pytest.raises(ValueError, match="velocity_cap"):
        gym.make(se.ENV_IDS["cartpole"], velocity_cap=0.0)
    with pytest.raises(ValueError, match="double_cartpole"):
        se.score_policy(lambda obs: obs[:, :1], "cart_pole")
    with pytest.raises(ValueError, match="selection"):
        se.score_policy(lambda obs: obs[:, :1], "cartpole", bank="train")
