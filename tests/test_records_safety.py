"""Committed records are never replaced by a plain command: every way of naming a folder under results/ (relative,
trailing slash, '..', absolute, a symlink) is refused in one line, before any work, unless --overwrite is given;
the default outputs are under runs/."""

import hashlib
import os

import pytest

import probe_critic
import to_ipopt
import toy_double_integrator as toy
from stabilize_utils.cli import committed_record_reason, in_records, real_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def digests(folder):
    return {
        name: hashlib.sha256(open(os.path.join(folder, name), "rb").read()).hexdigest()
        for name in sorted(os.listdir(folder))
        if os.path.isfile(os.path.join(folder, name))
    }


def path_forms(tmp_path, folder):
    """The same committed folder named six ways, from the repository root as the current folder."""
    link = tmp_path / "link"
    os.symlink(os.path.join(ROOT, folder), link)
    return [folder, folder + "/", f"./{folder}/../{os.path.basename(folder)}", os.path.join(ROOT, folder), str(link)]


@pytest.mark.parametrize(
    "main, folder, flags",
    [
        (toy.main, "results/toy", []),
        (to_ipopt.main, "results/to_ipopt", ["--report-only"]),
        (probe_critic.main, "results/probe", ["--table2"]),
    ],
)
def test_a_committed_record_is_refused_whatever_the_path_form(main, folder, flags, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    before = digests(os.path.join(ROOT, folder))
    forms = path_forms(tmp_path, folder)
    for form in forms:
        assert main([*flags, "--out-dir", form]) == 2, form
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "give --overwrite to replace it" in err, (form, err)
        assert digests(os.path.join(ROOT, folder)) == before


def test_the_committed_folder_is_recognised_in_every_form(tmp_path):
    (tmp_path / "records").mkdir()
    (tmp_path / "records" / "r.json").write_text("{}")
    os.symlink(os.path.join(ROOT, "results"), tmp_path / "results_link")
    assert in_records(real_path(str(tmp_path / "results_link" / "toy")))
    assert not in_records(real_path(str(tmp_path / "records")))
    assert committed_record_reason(str(tmp_path / "records"), ("r.json",), False) is None  # not under results/
    assert committed_record_reason(os.path.join(ROOT, "results", "toy"), ("absent.json",), False) is None
    assert committed_record_reason(os.path.join(ROOT, "results", "toy"), ("chain_table.md",), True) is None
    assert "chain_table.md" in committed_record_reason(
        os.path.join(ROOT, "results", "toy/"), ("chain_table.md",), False
    )


def test_default_outputs_are_under_runs():
    assert toy.Args().out_dir.startswith("runs/") and to_ipopt.Args().out_dir.startswith("runs/")
    assert probe_critic.Args().out_dir.startswith("runs/")
