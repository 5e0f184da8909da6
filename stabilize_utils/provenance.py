"""Where a record comes from: the commit of the code that made it (and whether the tree differed from it), the
command line, and the numerics signature of the machine (stabilize_utils.numerics). Read from git in a clone; in a
`git archive` snapshot (no .git) from RELEASE_FILE, which git archive fills in (.gitattributes: export-subst)."""

import os
import shlex
import subprocess
import sys
from typing import List, Optional

from stabilize_utils.cli import ROOT
from stabilize_utils.numerics import numerics_signature

RELEASE_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "release.txt")  # "$Format:%H$" in git


def git(*argv: str) -> Optional[str]:
    try:
        done = subprocess.run(["git", "-C", ROOT, *argv], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def code_commit() -> dict:
    """{"commit": 40 hex digits or None, "dirty": True / False / None}: a clone's HEAD and whether its tracked files
    differ from it (git status, untracked files aside); a snapshot's commit from RELEASE_FILE (dirty: None, unknown)."""
    if os.path.isdir(os.path.join(ROOT, ".git")) or os.path.isfile(os.path.join(ROOT, ".git")):
        commit = git("rev-parse", "HEAD")
        status = git("status", "--porcelain", "--untracked-files=no")
        return dict(commit=commit, dirty=None if status is None else bool(status))
    try:
        with open(RELEASE_FILE) as f:
            text = f.read().strip()
    except OSError:
        text = ""
    commit = text if len(text) == 40 and all(c in "0123456789abcdef" for c in text) else None
    return dict(commit=commit, dirty=None)


def provenance(argv: Optional[List[str]] = None) -> dict:
    """A record's provenance: commit, dirty, the command line (argv: sys.argv) and the numerics signature."""
    argv = sys.argv if argv is None else argv
    command = shlex.join(["python", os.path.relpath(argv[0], ROOT) if argv and argv[0] else "?", *argv[1:]])
    return dict(**code_commit(), command=command, numerics=numerics_signature())
