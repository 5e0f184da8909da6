"""Command-line errors shared by the experiment scripts: bad input is one line, exit status 2, nothing written."""

import contextlib
import io
import os
import re
import signal
import sys
import tempfile
from typing import Optional

import torch
import tyro


class ConfigError(ValueError):
    """Bad user input: reported as one line, exit status 2, nothing written."""


def refuse(message: str):
    """Bad user input outside a ConfigError handler: 'error: <message>' on stderr, exit status 2."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def choices_in_order(match: "re.Match") -> str:
    """tyro's 'Expected one of (...)' of a choice flag, its choices sorted and without the 'None' of an optional
    tuple (tyro lists a set, in an order that changes from run to run)."""
    choices = sorted(c for c in re.findall(r"'([^']*)'", match.group(1)) if c != "None")
    return "Expected one of: " + ", ".join(choices)


def parse_cli(cls, argv=None, **kwargs):
    """tyro.cli, except that a bad command line (an unknown choice, a malformed number) is reported as one line,
    'error: <tyro's message>', with tyro's exit status 2, instead of tyro's framed box. Used by every script."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(cls, args=argv, **kwargs)
    except BrokenPipeError:  # --help into a reader that closed early (| head): quiet, as a C program's SIGPIPE
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the exit's flush would raise again
        raise SystemExit(128 + signal.SIGPIPE) from None
    except SystemExit as exc:
        text = captured.getvalue()
        if exc.code:
            message = []
            for line in text.splitlines()[1:]:  # the first line is the frame's top, with the error's title
                line = re.sub(r"^\s*[│|]\s?|\s*[│|]\s*$", "", line).strip()
                if re.fullmatch(r"[─\-+╰╯ ]*", line):  # the separator before tyro's help hint, or the frame's bottom
                    if message:
                        break
                    continue
                message.append(line)
            text = "error: " + " ".join(message or [text.strip()]) + "\n"
            text = re.sub(r"Expected one of \((.*?)\)\s*(?=[.,]|$)", choices_in_order, text)
        sys.stderr.write(text)
        raise


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository
RECORDS_DIR = os.path.join(ROOT, "results")  # the committed records: written only with an explicit --out-dir


def real_path(path: Optional[str]) -> Optional[str]:
    """A folder or file flag as one canonical absolute path (~ expanded, symlinks and '..' resolved, no trailing
    slash), so that every way of naming the same place compares equal. Applied where a flag is read."""
    return None if path is None else os.path.realpath(os.path.expanduser(path))


def in_records(path: str) -> bool:
    """Is `path` (a real_path) the repository's results/ or inside it?"""
    return os.path.commonpath([path, RECORDS_DIR]) == RECORDS_DIR


def committed_record_reason(out_dir: str, names, overwrite: bool) -> Optional[str]:
    """Why writing `names` into `out_dir` would replace a committed record (None: it would not): an output folder
    under the repository's results/ that already holds one of them is written only with --overwrite."""
    out_dir = real_path(out_dir)
    present = [n for n in names if os.path.lexists(os.path.join(out_dir, n))]
    if overwrite or not present or not in_records(out_dir):
        return None
    return f"it holds the committed record {', '.join(present)}; give --overwrite to replace it, or another --out-dir"


def unwritable_reason(path: str) -> Optional[str]:
    """Why `path` cannot be an output folder (None: it is a writable directory or can be created), so that a bad
    folder flag fails with one line before anything is written. Used by every script that writes."""
    if os.path.lexists(path):
        if not os.path.isdir(path):
            return "it exists and is not a directory"
        return None if can_create_in(path) else "it is not writable"
    parent = os.path.dirname(os.path.abspath(path))
    while not os.path.lexists(parent):  # the nearest existing ancestor decides whether the folder can be made
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        return f"{parent} is not a directory, so the folder cannot be created"
    if not can_create_in(parent):
        return f"{parent} is not writable, so the folder cannot be created"
    return None


def can_create_in(folder: str) -> bool:
    """Can a file be created in this folder? Tried, not read off the permission bits (root passes os.access on
    /proc and on read-only mounts); the probe file is removed at once."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return False
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".write_probe_")
    except OSError:
        return False
    os.close(fd)
    os.remove(probe)
    return True


def torch_device(spec: str, here: bool = True) -> torch.device:
    """--device: a torch device this machine has (cpu, cuda, cuda:N); ConfigError naming what is missing. here=False:
    only the spelling is checked (the device of a cluster's nodes). The one device check of every script."""
    try:
        device = torch.device(spec)
    except RuntimeError:
        raise ConfigError(f"--device {spec!r} is not a torch device (e.g. cpu, cuda, cuda:0)") from None
    if not here:
        return device
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {spec}: CUDA is not available on this machine; use --device cpu")
    if device.type == "cuda" and (device.index or 0) >= torch.cuda.device_count():
        raise ConfigError(f"--device {spec}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"--device {spec}: only cpu and cuda are supported")
    return device


def check_choices(settings: dict, choices: dict, optional=()):
    """ConfigError for the first setting that is not one of its choices ({name: allowed}); None passes only for
    the names in `optional` (unset: the preset's or the task's). tyro refuses these on a command line already; this
    checks settings built in code (sweep.py)."""
    for name, allowed in choices.items():
        value = settings.get(name)
        if value not in allowed and not (value is None and name in optional):
            flag = name.replace("_", "-")
            raise ConfigError(f"unknown --{flag} {value!r}; choose one of: {', '.join(allowed)}")


def check_ranges(settings: dict, ranges):
    """ConfigError for the first setting outside its range: rows (names, what is allowed, test of a value), the
    message '--name must be <allowed>, got <value>'. The test decides whether None is allowed (an absent setting
    is None); a value it cannot compare (None where a number is needed, an int beyond float range) is refused."""
    for names, allowed, test in ranges:
        for name in names.split():
            value = settings.get(name)
            try:
                ok = test(value)
            except (TypeError, OverflowError):
                ok = False
            if not ok:
                raise ConfigError(f"--{name.replace('_', '-')} must be {allowed}, got {value}")
