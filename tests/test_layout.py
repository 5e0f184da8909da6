"""The repository's layout: one home per role (experiment scripts at the top, stabilize_utils/ for what they share,
analysis/ for programs that turn records into tables, benchmarks/, scripts/, records only under results/), imports
that go one way (no cycle, counting imports inside functions), no sys.path edits, and every records folder listed
with the command that wrote it."""

import ast
import glob
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = ["ppo_stabilize", "ppo_stabilize_warp", "to_ipopt", "probe_critic", "toy_double_integrator", "play", "sweep"]
PACKAGES = ["stabilize_utils", "analysis", "benchmarks"]


def repository_modules() -> dict:
    """module name -> file, for the scripts and the packages' modules."""
    modules = {name: os.path.join(ROOT, f"{name}.py") for name in SCRIPTS}
    for package in PACKAGES:
        for path in glob.glob(os.path.join(ROOT, package, "*.py")):
            name = os.path.splitext(os.path.basename(path))[0]
            modules[package if name == "__init__" else f"{package}.{name}"] = path
    return modules


def imported(path: str, modules: dict) -> set:
    """The repository modules a file imports anywhere in it (top level, functions, conditionals)."""
    found = set()
    for node in ast.walk(ast.parse(open(path).read())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        found.update(n for n in names if n in modules)
    return found


def test_imports_form_no_cycle():
    modules = repository_modules()
    graph = {name: imported(path, modules) - {name} for name, path in modules.items()}
    state = {}

    def visit(name, trail):
        if state.get(name) == "done":
            return
        assert state.get(name) != "open", "import cycle: " + " -> ".join(trail + [name])
        state[name] = "open"
        for other in sorted(graph[name]):
            visit(other, trail + [name])
        state[name] = "done"

    for name in sorted(graph):
        visit(name, [])
    # the utilities import no experiment script; the scripts import no analysis program
    for name in modules:
        if name.startswith("stabilize_utils"):
            assert not graph[name] & set(SCRIPTS), (name, graph[name])
        if name in SCRIPTS:
            assert not any(m.startswith("analysis") for m in graph[name]), (name, graph[name])


def test_no_sys_path_edits_and_no_program_under_results():
    tracked = [p for p in glob.glob(os.path.join(ROOT, "**", "*.py"), recursive=True) if "/." not in p]
    edits = [p for p in tracked if re.search(r"sys\.path\.(insert|append)", open(p).read())]
    assert edits == [p for p in edits if p.endswith("test_layout.py")]  # this file names it only
    assert not glob.glob(os.path.join(ROOT, "results", "**", "*.py"), recursive=True)
    assert not glob.glob(os.path.join(ROOT, "results", "**", "*.sh"), recursive=True)


def test_every_results_folder_is_listed_with_its_command():
    import fnmatch

    with open(os.path.join(ROOT, "results", "README.md")) as f:
        rows = [line.split("|") for line in f if line.startswith("| `")]
    listed = {name.rstrip("/") for row in rows for name in re.findall(r"`([^`]+)`", row[1])}
    assert all(row[3].strip() for row in rows)  # every row names the command that wrote it
    for entry in sorted(os.listdir(os.path.join(ROOT, "results"))):
        if entry != "README.md":
            assert any(fnmatch.fnmatch(entry, pattern) for pattern in listed), f"results/{entry}: not in its README"


def test_experiment_script_sizes():
    """The layout's targets: the experiment in one file of at most 1,500 lines, whose train() is the PPO loop on one
    screen (at most 60 lines), and a sweep driver of at most 600 lines."""
    lines = {name: open(os.path.join(ROOT, f"{name}.py")).read().count("\n") for name in ("ppo_stabilize", "sweep")}
    assert lines["ppo_stabilize"] <= 1500 and lines["sweep"] <= 600, lines
    tree = ast.parse(open(os.path.join(ROOT, "ppo_stabilize.py")).read())
    train = next(node for node in tree.body if isinstance(node, ast.FunctionDef) and node.name == "train")
    assert train.end_lineno - train.lineno + 1 <= 60
