"""Every documented command leaves the tree clean: each command line of a ```bash block in README.md and
docs/*.md has an entry in tests/documented_commands.py (documented text -> smoke command, with the reason where
they differ), and each smoke, run with bash in a scratch copy of the repository (its tracked files, committed into a
fresh git repository), leaves `git status` showing nothing outside runs/ (git-ignored): no tracked file changed, no
new file beside the committed ones."""

import glob
import os
import re
import resource
import shutil
import subprocess
import sys
import time

import pytest
from documented_commands import ENTRIES

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = ["README.md", *sorted(os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "docs", "*.md")))]


def documented_commands() -> dict:
    """{command text: [files it is documented in]} over the ```bash blocks of README.md and docs/*.md: each line,
    its trailing `# comment` cut and blanks collapsed; blank and comment-only lines skipped."""
    found = {}
    for doc in DOCS:
        with open(os.path.join(ROOT, doc), encoding="utf-8") as f:
            blocks = re.findall(r"^```bash[ \t]*\n(.*?)^```", f.read(), flags=re.S | re.M)
        for line in (line for block in blocks for line in block.splitlines()):
            text = " ".join(re.sub(r"(^|\s)#.*$", "", line).split())
            if text:
                found.setdefault(text, []).append(doc)
    return found


def test_every_documented_command_has_an_entry():
    documented = documented_commands()
    entries = [e.documented for e in ENTRIES if e.documented is not None]
    assert documented, "no ```bash block found in README.md and docs/*.md"
    repeated = sorted({t for t in entries if entries.count(t) > 1})
    missing = [f"{t}  ({', '.join(documented[t])})" for t in documented if t not in entries]
    stale = [t for t in entries if t not in documented]
    assert not repeated, "entries repeated in tests/documented_commands.py:\n  " + "\n  ".join(repeated)
    assert not missing, "documented commands without an entry in tests/documented_commands.py:\n  " + "\n  ".join(
        missing
    )
    assert not stale, "entries of tests/documented_commands.py no longer documented:\n  " + "\n  ".join(stale)
    for e in ENTRIES:
        assert e.documented == e.smoke or e.reason, f"{e.documented}: its smoke differs, give the reason"


def git(args, cwd) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout


def scratch_copy(dest: str) -> str:
    """The repository's tracked files (as they are in the working tree) in a fresh git repository at dest, committed
    (so `git status --porcelain` starts empty)."""
    files = [p for p in git(["ls-files", "-z"], ROOT).split("\0") if p and os.path.isfile(os.path.join(ROOT, p))]
    for path in files:
        os.makedirs(os.path.dirname(os.path.join(dest, path)), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, path), os.path.join(dest, path))
    git(["init", "-q"], dest)
    git(["config", "user.name", "documented-commands test"], dest)
    git(["config", "user.email", "test@localhost"], dest)
    git(["config", "commit.gpgsign", "false"], dest)
    git(["add", "-A"], dest)
    git(["commit", "-q", "--no-verify", "-m", "scratch"], dest)
    assert git(["status", "--porcelain", "--untracked-files=all"], dest) == ""
    return dest


def environment(scratch: str) -> dict:
    env = dict(os.environ)
    # the repository is pip-installed in editable mode pointing at the original: without PYTHONPATH, analysis/
    # programs would import (and write beside) the original's modules
    env["PYTHONPATH"] = scratch
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    env["VIRTUAL_ENV"] = os.path.dirname(os.path.dirname(sys.executable))
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    env.pop("RAY_ADDRESS", None)
    return env


def outside_runs(scratch: str) -> list:
    """`git status --porcelain` lines (tracked and untracked, ignored files aside) of anything outside runs/."""
    lines = git(["status", "--porcelain", "--untracked-files=all"], scratch).splitlines()
    return [line for line in lines if not line[3:].strip('"').startswith("runs/")]


def run_entries(entries, scratch: str) -> list:
    """Run each smoke in the scratch copy; returns the problems, one string each."""
    env, problems, timings = environment(scratch), [], []
    for e in entries:
        start, cpu = time.monotonic(), children_cpu_s()
        try:
            proc = subprocess.run(
                ["bash", "-c", e.smoke], cwd=scratch, env=env, capture_output=True, text=True, timeout=e.timeout_s
            )
            status, output = proc.returncode, proc.stdout + proc.stderr
        except subprocess.TimeoutExpired as exc:
            status, output = f"timed out after {e.timeout_s} s", f"{exc.stdout or ''}{exc.stderr or ''}"
        timings.append((children_cpu_s() - cpu, time.monotonic() - start, e.smoke))
        label = f"{e.documented or '(setup)'}\n    smoke: {e.smoke}"
        allowed = e.status if isinstance(e.status, tuple) else (e.status,)
        if status not in allowed:
            tail = "\n      ".join(str(output).strip().splitlines()[-8:])
            problems.append(f"{label}\n    exit status {status}, expected {e.status}:\n      {tail}")
        elif status != 0 and "Traceback (most recent call last)" in output and 1 not in allowed:
            problems.append(f"{label}\n    refused with a traceback, not in one line")
        dirty = outside_runs(scratch)
        if dirty:
            problems.append(f"{label}\n    left outside runs/:\n      " + "\n      ".join(dirty))
            git(["add", "-A"], scratch)  # so the next command is judged on its own
            git(["commit", "-q", "--no-verify", "-m", f"after {e.smoke}"], scratch)
    print(f"\n{sum(t[0] for t in timings):.0f} s CPU, {sum(t[1] for t in timings):.0f} s wall; the longest:")
    for cpu_s, wall_s, smoke in sorted(timings, reverse=True)[:8]:
        print(f"{cpu_s:6.1f} s CPU {wall_s:6.1f} s wall  {smoke}")
    return problems


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def cuda_available() -> bool:
    import torch

    return torch.cuda.is_available()


def selected(slow: bool):
    # a GPU command on a machine with a GPU would run at the paper's budget: not run there
    skip_gpu = cuda_available()
    return [e for e in ENTRIES if e.slow == slow and not (e.gpu and skip_gpu)]


def test_documented_commands_leave_the_tree_clean(tmp_path):
    scratch = scratch_copy(str(tmp_path / "repo"))
    problems = run_entries(selected(slow=False), scratch)
    assert not problems, f"{len(problems)} documented command(s):\n" + "\n".join(problems)


@pytest.mark.slow
def test_slow_documented_commands_leave_the_tree_clean(tmp_path):
    entries = selected(slow=True)
    if not entries:
        pytest.skip("no slow entry")
    scratch = scratch_copy(str(tmp_path / "repo"))
    problems = run_entries(entries, scratch)
    assert not problems, f"{len(problems)} documented command(s):\n" + "\n".join(problems)
