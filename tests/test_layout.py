"""The repository's layout: one home per role (experiment scripts at the top, stabilize_utils/ for what they share,
analysis/ for programs that turn records into tables, benchmarks/, scripts/, records only under results/), imports
that go one way (no cycle, counting imports inside functions), no sys.path edits, every records folder listed
with the command that wrote it, and code and docs that speak of the project as it is (its history goes to
CHANGELOG.md)."""

import ast
import glob
import os
import re
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = [
    "ppo_stabilize",
    "ppo_stabilize_warp",
    "to_ipopt",
    "probe_critic",
    "toy_double_integrator",
    "play",
    "sweep",
    "stabilize_envs",
]
PACKAGES = ["stabilize_utils", "analysis", "benchmarks", "benchmarks.peers"]


def repository_modules() -> dict:
    """module name -> file, for the scripts and the packages' modules."""
    modules = {name: os.path.join(ROOT, f"{name}.py") for name in SCRIPTS}
    for package in PACKAGES:
        for path in glob.glob(os.path.join(ROOT, *package.split("."), "*.py")):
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


# Phrases of a project's history rather than of the project; CHANGELOG.md is their home. Records under results/
# and the tests' fixtures keep what they were written with.
HISTORY_PHRASES = [
    r"\bfrom now on\b",
    r"\bso far\b",
    r"\bround [0-9]\b",
    r"\bcommit [0-9a-f]{7,}\b",
    r"\ba first version\b",
    r"\bspeed goals?\b",
    r"\bkept since \d{4}-\d\d-\d\d\b",
    r"\bearlier releases\b",
]
HISTORY_EXEMPT = ("CHANGELOG.md", "results/", "tests/fixtures/", "tests/test_layout.py")


def tracked_files() -> list:
    """The repository's tracked files (git ls-files), paths relative to ROOT."""
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [p for p in out.decode().split("\0") if p]


def history_phrases(paths: list, root: str = ROOT) -> list:
    """'path:line: text' for every line of the text files among paths (relative to root) that holds a history
    phrase."""
    pattern = re.compile("|".join(HISTORY_PHRASES), re.I)
    hits = []
    for path in paths:
        if path.startswith(HISTORY_EXEMPT) or not os.path.isfile(os.path.join(root, path)):
            continue
        with open(os.path.join(root, path), "rb") as f:
            data = f.read()
        if b"\0" in data:  # binary
            continue
        for number, line in enumerate(data.decode("utf-8", "replace").splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{path}:{number}: {line.strip()}")
    return hits


def test_history_phrases_only_in_the_changelog():
    hits = history_phrases(tracked_files())
    assert not hits, "history phrases outside CHANGELOG.md:\n" + "\n".join(hits)


def test_history_phrases_are_found(tmp_path):
    # the check itself: each phrase is caught in a file outside the exemptions, and not in the changelog
    (tmp_path / "docs").mkdir()
    samples = [
        "From now on x.",
        "as so far",
        "Round 2 (a)",
        "commit d0dd86c's code",
        "A first version",
        "speed goal",
        "kept since 2026-12-18",
        "the earlier releases' numbers",
    ]
    (tmp_path / "docs" / "a.md").write_text("\n".join(samples + ["the project as it is"]) + "\n")
    (tmp_path / "CHANGELOG.md").write_text("\n".join(samples) + "\n")
    hits = history_phrases(["docs/a.md", "CHANGELOG.md"], root=str(tmp_path))
    assert [h.split(":")[1] for h in hits] == [str(i) for i in range(1, len(samples) + 1)]


TABLE_CELL = 250  # README.md and RESULTS.md: a table cell a reader takes in at a glance; longer belongs in prose


def long_table_cells(text: str):
    """(line number, cell length) of each markdown table cell longer than TABLE_CELL ('\\|' is not a cell border)."""
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("|"):
            cells = re.split(r"(?<!\\)\|", line.strip().strip("|"))
            longest = max(len(c.strip()) for c in cells)
            if longest > TABLE_CELL:
                yield number, longest


def test_readme_and_results_table_cells_are_short():
    for name in ("README.md", "RESULTS.md"):
        with open(os.path.join(ROOT, name)) as f:
            assert not list(long_table_cells(f.read())), name


def test_long_table_cells_are_found():
    assert list(long_table_cells("| a | " + "x" * 251 + " |\n| short | cell |")) == [(1, 251)]
    assert not list(long_table_cells("| a \\| b | c |\n" + "x" * 300))
