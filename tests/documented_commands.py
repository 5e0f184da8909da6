"""Every command line of a ```bash block in README.md and docs/*.md, and the smoke command that
tests/test_documented_commands.py runs for it in a scratch copy of the repository (each must leave the copy's git
tree clean outside runs/). One entry per documented text (after its trailing `# comment` is cut and blanks are
collapsed; a text documented in several files has one entry). `reason` says why the smoke differs from the
documented command; `status` is the exit status it must end with (a tuple: any of them); `gpu`: the documented
command needs a GPU, so on a machine without one it must refuse (no traceback) and on a machine with one it is not
run (it would train at the paper's budget); `slow`: run only under `-m slow`; `setup`: not a documented command, a
step the later smokes need (e.g. the run folder a placeholder such as runs/<run> stands for).

The entries run in this order in one scratch copy, so a smoke may use what an earlier one left in runs/.
"""

from dataclasses import dataclass
from typing import Optional, Tuple, Union

# a tiny training run: one iteration of 4 envs x 8 steps, a 2-start selection bank, a checkpoint at iteration 0
TINY = "--iterations 1 --num-envs 4 --num-steps 8 --eval-bank-size 2 --checkpoint-interval 1 --no-progress"
SHRUNK = "at smoke size (--iterations 1 --num-envs 4 --num-steps 8 --eval-bank-size 2 --checkpoint-interval 1)"
GPU = "needs a GPU: run as is, it must refuse in one line (exit 2) and write nothing in the tree"
# a peer library's run at smoke size (benchmarks/peers/): one iteration of 4 envs x 8 steps, a 2-start bank
PEER = "--iterations 1 --num-envs 4 --num-steps 8 --eval-bank-size 2 --checkpoint-interval 1"
# toy_double_integrator.py at smoke size: one PPO iteration of 4 plants over 10 steps, 2 evaluation starts
TOY = "--iterations 1 --num-envs 4 --eval-bank-size 2 --horizon 10 --eval-horizon 10"
# to_ipopt.py at smoke size: one start, one guess, a 10-step horizon, 3 IPOPT iterations, one process
IPOPT = "--betas 0 --bank-size 1 --inits hold --horizon 10 --max-iter 3 --no-progress"


@dataclass(frozen=True)
class Entry:
    documented: Optional[str]  # None: a setup step
    smoke: str
    reason: str = ""
    status: Union[int, Tuple[int, ...]] = 0
    gpu: bool = False
    slow: bool = False
    timeout_s: int = 120


ENTRIES = (
    # README.md, Quick start: also the setup of runs/tiny, the run folder that runs/<run>, runs/A stand for
    Entry(
        "python3 -m venv .venv && . .venv/bin/activate && pip install -r requirements.txt && python ppo_stabilize.py",
        f"python ppo_stabilize.py {TINY} --run-name tiny",
        "the venv exists already (creating one and installing would take minutes and the network): the main job "
        f"alone, {SHRUNK}, named tiny: the run folder of the placeholders below",
    ),
    Entry(
        'python -m pytest -q -n 2 --dist loadfile -m "not slow" tests',
        "python -m pytest --co -q -p no:cacheprovider tests/test_layout.py",
        "the test command itself (this test is in the suite): collect one test file only",
    ),
    Entry(
        "python ppo_stabilize.py --task humanoid --beta 0",
        f"python ppo_stabilize.py --task humanoid --beta 0 {TINY}",
        f"{SHRUNK}; the CPU preset takes two hours",
    ),
    Entry(
        "python ppo_stabilize.py --task pendubot --beta 1 --velocity-cap 4",
        f"python ppo_stabilize.py --task pendubot --beta 1 --velocity-cap 4 {TINY}",
        SHRUNK,
    ),
    Entry(
        "python ppo_stabilize.py --task franka --iterations 2 --num-envs 16 --num-steps 32 --eval-bank-size 8",
        f"python ppo_stabilize.py --task franka {TINY}",
        "the documented smoke, smaller still",
    ),
    Entry("tensorboard --logdir runs", "tensorboard --help", "serves until stopped: its --help only"),
    # README.md, Paper scale on a GPU
    Entry(
        "pip install -r requirements.txt",
        "grep -v '^-e' requirements.txt | python -m pip install --no-index --dry-run -r /dev/stdin",
        "installs nothing: checks, offline, that the venv holds every pin; `-e .` is left out, as installing it "
        "would point the venv's editable install at the scratch copy",
    ),
    Entry(
        "bash benchmarks/gpu_check.sh cuda runs/gpu_check.json",
        "bash benchmarks/gpu_check.sh cuda runs/gpu_check.json",
        GPU,
        2,
        gpu=True,
    ),
    Entry(
        "python ppo_stabilize.py --task humanoid --preset paper --sim warp --device cuda",
        "python ppo_stabilize.py --task humanoid --preset paper --sim warp --device cuda",
        GPU,
        2,
        gpu=True,
    ),
    Entry(
        "python ppo_stabilize.py --task humanoid --preset paper --sim warp --device cuda --deterministic True",
        "python ppo_stabilize.py --task humanoid --preset paper --sim warp --device cuda --deterministic True",
        GPU,
        2,
        gpu=True,
    ),
    # docs/ppo_stabilize.md, Usage
    Entry(
        "python ppo_stabilize.py --task acrobot --obs no-velocity",
        f"python ppo_stabilize.py --task acrobot --obs no-velocity {TINY}",
        SHRUNK,
    ),
    Entry(
        "python ppo_stabilize.py --task cartpole --preset paper --device cuda",
        "python ppo_stabilize.py --task cartpole --preset paper --device cuda",
        GPU,
        2,
        gpu=True,
    ),
    Entry(
        "python ppo_stabilize.py --task cartpole --capture-video",
        "python ppo_stabilize.py --task cartpole --capture-video "
        + TINY.replace("--eval-bank-size 2", "--eval-bank-size 1"),
        f"{SHRUNK}, one evaluation start (the MP4 shows the bank's starts one after the other)",
    ),
    Entry(
        "python play.py runs/<run>",
        "python play.py runs/tiny --num-starts 1",
        "runs/tiny (README's first entry); --num-starts 1: its bank has 2 starts (play's default shows 4)",
    ),
    Entry("python ppo_stabilize.py --help", "python ppo_stabilize.py --help"),
    # docs/ppo_stabilize.md, Long runs
    Entry(
        "python ppo_stabilize.py --task acrobot --preset cpu-long --seed 0 --sim-threads 1 --torch-threads 1",
        "python ppo_stabilize.py --task acrobot --preset cpu-long --seed 0 --sim-threads 1 --torch-threads 1 "
        + TINY.replace(" --no-progress", "")
        + " --run-name longtiny",
        f"{SHRUNK}, named longtiny: the cpu-long run of the long_runs.py entries",
    ),
    Entry(
        "python analysis/long_runs.py save",
        "python analysis/long_runs.py save --long-dir runs/long",
        "writes results/long/<run>/ on purpose (the committed long runs, 'then commit'): the smoke saves runs/longtiny "
        "into runs/long instead",
    ),
    Entry(
        "python analysis/long_runs.py continue <run>",
        "python analysis/long_runs.py continue longtiny --long-dir runs/long --iterations 2",
        "the saved smoke run, one more iteration (a committed run would train for hours)",
    ),
    Entry(
        "python analysis/long_runs.py report",
        "python analysis/long_runs.py report",
        "as is: it rewrites results/long/<task>.png and table.md from the committed records, byte for byte",
    ),
    Entry(
        "python analysis/long_runs.py test-bank",
        "python analysis/long_runs.py test-bank --long-dir runs/long",
        "writes best_test / final_test into results/long/*/summary.json on purpose, by replaying every committed run "
        "(minutes; the replayed floats hold per kind of CPU): the smoke replays the saved smoke run",
    ),
    Entry(
        "setsid bash scripts/long_runs.sh &",
        "QUEUE='cartpole 7 0 full none 1 cpu' bash scripts/long_runs.sh",
        "the queue trains for days, in the background: one line of one iteration (QUEUE, the script's own override), "
        "in the foreground",
        timeout_s=180,
    ),
    Entry(
        "python analysis/hold_diagnosis.py",
        "python analysis/hold_diagnosis.py --runs runs/longtiny --out runs/hold_diagnosis",
        "writes results/long/hold_diagnosis/ on purpose, replaying every committed planar run (half a minute; byte for "
        "byte here, but the replayed floats hold per kind of CPU): the smoke replays runs/longtiny into runs/",
    ),
    # docs/ppo_stabilize.md, Warp backend
    Entry(
        "python ppo_stabilize.py --task cartpole --sim warp --device cpu --num-envs 8",
        "python ppo_stabilize.py --task cartpole --sim warp --device cpu "
        + TINY.replace("--num-envs 4", "--num-envs 8"),
        f"{SHRUNK} with the documented 8 envs; about a minute even so (Warp's CPU kernels), hence slow",
        slow=True,
        timeout_s=600,
    ),
    Entry(
        "python benchmarks/warp_parity.py --device cuda",
        "python benchmarks/warp_parity.py --device cuda",
        GPU,
        2,
        gpu=True,
    ),
    Entry(
        "python benchmarks/throughput.py --task humanoid --sim warp --device cuda --num-envs 4096 --preset paper",
        "python benchmarks/throughput.py --task humanoid --sim warp --device cuda --num-envs 4096 --preset paper",
        GPU,
        2,
        gpu=True,
    ),
    Entry(
        "bash benchmarks/gpu_check.sh", "bash benchmarks/gpu_check.sh", f"{GPU} (the JSON goes to runs/)", 2, gpu=True
    ),
    # docs/probe_critic.md
    Entry(
        "python sweep.py cap --tasks pendubot franka --seeds 42 --betas 0 1",
        f"python sweep.py cap --tasks pendubot franka --seeds 42 --betas 0 1 {TINY} --dry-run",
        "six CPU-preset runs, 1.5 core-hours: the plan only (the grids' training and records: sweep.py beta's entry)",
    ),
    Entry(
        "python probe_critic.py --table2",
        "python probe_critic.py --table2",
        "as is: a fresh copy has no Table 2 run, so it refuses in one line naming the commands that make them",
        2,
    ),
    Entry(
        "python probe_critic.py --experiment cap --table2",
        "python probe_critic.py --experiment cap --table2",
        "as is: none of results/cap's runs is in runs/, so it refuses in one line",
        2,
    ),
    Entry(
        "python probe_critic.py --runs runs/A runs/B",
        "python probe_critic.py --runs runs/tiny runs/longtiny",
        "two smoke runs for the placeholders",
    ),
    # docs/sweep.md
    Entry(
        "python sweep.py beta --tasks cartpole pendubot --seeds 0 1 2",
        f"python sweep.py beta --tasks cartpole --seeds 0 --betas 0 {TINY} --jobs 1",
        f"one task, seed and beta, {SHRUNK}: a private Ray, one run, its record in runs/records/",
    ),
    Entry("python sweep.py beta --iterations 100 --dry-run", "python sweep.py beta --iterations 100 --dry-run"),
    Entry(
        "python sweep.py no-velocity",
        f"python sweep.py no-velocity --tasks cartpole --seeds 0 {TINY} --dry-run",
        "every task x 5 seeds at the CPU preset: the plan only (training and records: sweep.py beta's entry)",
    ),
    Entry(
        "python sweep.py cap",
        f"python sweep.py cap --tasks pendubot --seeds 0 {TINY} --dry-run",
        "90 CPU-preset runs: the plan only (training and records: sweep.py beta's entry)",
    ),
    Entry(
        "python sweep.py completeness",
        f"python sweep.py completeness --seeds 0 {TINY} --dry-run",
        "50 CPU-preset runs: the plan only (training and records: sweep.py beta's entry)",
    ),
    Entry(
        "python sweep.py cap --address head-node:6379",
        "python sweep.py cap --address head-node:6379",
        "as is: no such cluster, so it refuses in one line before any run or write",
        2,
    ),
    Entry(
        "python analysis/grid_tables.py report beta",
        "python analysis/grid_tables.py report beta",
        "as is: it rewrites results/beta's tables and figures from the committed records, byte for byte",
    ),
    Entry(
        "python analysis/grid_tables.py collect --runs-dir runs --out runs/collected --beta 0",
        "python analysis/grid_tables.py collect --runs-dir runs --out runs/collected --beta 0",
    ),
    # docs/to_ipopt.md
    Entry(
        "python to_ipopt.py --jobs 2", f"python to_ipopt.py --jobs 1 --tasks pendubot {IPOPT}", "one solve, one process"
    ),
    Entry(
        "python to_ipopt.py --tasks pendubot --betas 0 0.3 2 --bank-size 2 --inits hold swing "
        "--out-dir runs/to_ipopt_small",
        f"python to_ipopt.py --tasks pendubot {IPOPT} --out-dir runs/to_ipopt_small",
        "one solve (12 take a minute)",
    ),
    # docs/toy_double_integrator.md
    Entry(
        "python toy_double_integrator.py", f"python toy_double_integrator.py {TOY}", "one iteration (150 take 2 min)"
    ),
    Entry(
        "python toy_double_integrator.py --mode chain --order 3 --obs-order 2",
        f"python toy_double_integrator.py --mode chain --order 3 --obs-order 2 {TOY}",
        "one iteration",
    ),
    Entry(
        "python toy_double_integrator.py --mode table --iterations 120",
        f"python toy_double_integrator.py --mode table {TOY} --orders 2 --seeds 0",
        "one iteration, d = 2, seed 0",
    ),
    # docs/peers.md (the peer libraries: requirements-peers.txt, installed in CI)
    Entry(
        "pip install -r requirements.txt -r requirements-peers.txt",
        "grep -hv '^-e' requirements.txt requirements-peers.txt | python -m pip install --no-index --dry-run "
        "-r /dev/stdin",
        "installs nothing: checks, offline, that the venv holds every pin of both files (`-e .` left out)",
    ),
    Entry(
        "python benchmarks/peers/rsl_rl_ppo.py --task cartpole --beta 0 --seed 0 --torch-threads 1 --sim-threads 1",
        f"python benchmarks/peers/rsl_rl_ppo.py --task cartpole --beta 0 --seed 0 --torch-threads 1 --sim-threads 1 "
        f"{PEER}",
        f"{SHRUNK}; the CPU preset takes minutes",
    ),
    Entry(
        "python benchmarks/peers/sb3_ppo.py --task pendubot --beta 1 --seed 2 --torch-threads 1 --sim-threads 1",
        "python benchmarks/peers/sb3_ppo.py --task pendubot --beta 1 --seed 2 --torch-threads 1 --sim-threads 1 "
        f"{PEER}",
        f"{SHRUNK}; the CPU preset takes minutes",
    ),
    Entry("python benchmarks/peers/sb3_ppo.py --help", "python benchmarks/peers/sb3_ppo.py --help"),
    Entry(
        "python benchmarks/peers/speed.py",
        "python benchmarks/peers/speed.py --iterations 2 --num-envs 4 --num-steps 8 --eval-bank-size 2",
        "at smoke size (2 iterations of 4 envs x 8 steps, a 2-start bank)",
        timeout_s=300,
    ),
    Entry(
        "python benchmarks/peers/speed.py --out-dir results/peers/speed --overwrite",
        "python benchmarks/peers/speed.py --iterations 2 --num-envs 4 --num-steps 8 --eval-bank-size 2 --out-dir "
        "runs/peers/speed_committed",
        "at smoke size, into runs/ (the committed record changes only by the documented command, run on purpose)",
        timeout_s=300,
    ),
    Entry(
        "for lib in rsl_rl sb3; do for task in cartpole pendubot; do for beta in 0 1; do for seed in 0 1 2; do python "
        "benchmarks/peers/${lib}_ppo.py --task $task --beta $beta --seed $seed --torch-threads 1 --sim-threads 1; "
        "done; done; done; done",
        f"for lib in rsl_rl sb3; do python benchmarks/peers/${{lib}}_ppo.py --task cartpole --beta 1 --seed 1 "
        f"--torch-threads 1 --sim-threads 1 {PEER} || exit 1; done",
        f"one cell of the grid per library, {SHRUNK}",
    ),
)
