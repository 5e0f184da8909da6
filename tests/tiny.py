"""The flags of a tiny training run of ppo_stabilize.py, shared by the tests that train one: a few envs, steps and
iterations, an 8-unit net, a 4-start selection bank, a checkpoint every iteration, one thread each. A smoke test
needs a run folder with every record in it, not a policy."""


def tiny_run_flags(num_envs: int = 8, num_steps: int = 16, iterations: int | None = 2) -> list:
    """The flags as an argv list; iterations None leaves the preset's (e.g. cpu-long's budget)."""
    flags = ["--num-envs", str(num_envs), "--num-steps", str(num_steps), "--checkpoint-interval", "1"]
    flags += ["--eval-bank-size", "4", "--hidden", "8", "--no-progress", "--sim-threads", "1", "--torch-threads", "1"]
    return flags if iterations is None else [*flags, "--iterations", str(iterations)]
