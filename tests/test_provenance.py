"""Provenance of a run: "-dirty" means the code that makes its numbers differs from the commit, nothing else; the
summary names the code each part of a run started with."""

import json
import subprocess

from conftest import QUIET, cell_overrides, compose_config

from susacer_jax.run import checkpoint, loop
from susacer_jax.run.loop import train
from susacer_jax.run.provenance import CODE_PATHS, REPO, code_version, resumed_code


def _git(repo, *args):
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


def test_dirty_counts_the_code_not_results_or_docs(tmp_path):
    repo = tmp_path / "repo"
    for name in ("susacer_jax/agent.py", "susacer_jax/configs/config.yaml", "results/run/evaluations.csv",
                 "docs/results.md"):
        (repo / name).parent.mkdir(parents=True, exist_ok=True)
        (repo / name).write_text("1\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "first")
    clean = code_version(repo)
    assert len(clean) == 10 and not clean.endswith("-dirty")
    # A campaign extending a committed run and a docs edit beside it leave the code clean.
    (repo / "results/run/evaluations.csv").write_text("2\n")
    (repo / "results/run/summary.json").write_text("{}\n")
    (repo / "docs/results.md").write_text("2\n")
    assert code_version(repo) == clean
    # A changed config, or a new module not yet committed, does not.
    (repo / "susacer_jax/configs/config.yaml").write_text("2\n")
    assert code_version(repo) == clean + "-dirty"
    _git(repo, "checkout", "--", "susacer_jax/configs/config.yaml")
    (repo / "susacer_jax/new.py").write_text("x = 1\n")
    assert code_version(repo) == clean + "-dirty"
    (tmp_path / "not_a_repo").mkdir()
    assert code_version(tmp_path / "not_a_repo") == "not a git checkout"
    # An installed package inside some other checkout (a virtual environment in a repository) is not one either.
    (repo / "venv/lib/site").mkdir(parents=True)
    assert code_version(repo / "venv/lib/site") == "not a git checkout"


def test_the_default_checkout_is_the_one_holding_the_code_paths():
    """code_version() with no argument asks git about REPO; were REPO a folder below the checkout's root, the
    CODE_PATHS would name nothing there and no run would ever read "-dirty"."""
    assert (REPO / "pyproject.toml").is_file()
    assert all((REPO / path).exists() for path in CODE_PATHS)


def test_a_resumed_run_names_each_version_that_ran_it():
    assert resumed_code("aaaa", "aaaa") == "aaaa"
    assert resumed_code("aaaa", "bbbb") == "aaaa, resumed at bbbb"
    assert resumed_code("aaaa, resumed at bbbb", "bbbb") == "aaaa, resumed at bbbb"
    assert resumed_code("aaaa, resumed at bbbb", "aaaa") == "aaaa, resumed at bbbb, resumed at aaaa"
    assert resumed_code(None, "bbbb") == "not recorded, resumed at bbbb"


def test_the_summary_names_the_code_at_the_start_of_each_part_not_at_the_end(tmp_path, monkeypatch):
    """code_version is replaced (what it isolates: a commit made while the run trains) by versions that change
    after the first call of each process; the summary must name the first one of each part."""
    def versions(*names):
        calls = iter(names)
        return lambda: next(calls, "committed-while-it-ran")

    overrides = cell_overrides("spring", "susacer")
    run = tmp_path / "run"
    monkeypatch.setattr(loop, "code_version", versions("aaaa"))
    train(compose_config(*overrides), run, log=QUIET)
    assert json.loads((run / "summary.json").read_text())["code"] == "aaaa"

    stopped = tmp_path / "stopped"
    monkeypatch.setattr(loop, "code_version", versions("aaaa"))
    train(compose_config(*overrides, "checkpoint.stop_after=0.001"), stopped, log=QUIET)
    monkeypatch.setattr(loop, "code_version", versions("bbbb"))
    task = [f"resume={stopped}", "checkpoint.stop_after=null"]
    train(checkpoint.resume_config(stopped, task, compose_config(*overrides, *task)), stopped, log=QUIET)
    assert json.loads((stopped / "summary.json").read_text())["code"] == "aaaa, resumed at bbbb"


def test_the_summary_names_the_cpu_of_each_part(tmp_path, monkeypatch):
    """cpu_description is replaced (what it isolates: a run resumed on another machine): a run resumed on a CPU of
    other vector extensions names both, as it names both commits."""
    overrides = cell_overrides("spring", "susacer")
    stopped = tmp_path / "stopped"
    monkeypatch.setattr(loop, "cpu_description", lambda: "EPYC, 2 cores, avx2")
    train(compose_config(*overrides, "checkpoint.stop_after=0.001"), stopped, log=QUIET)
    monkeypatch.setattr(loop, "cpu_description", lambda: "EPYC, 2 cores, avx2/avx512f")
    task = [f"resume={stopped}", "checkpoint.stop_after=null"]
    train(checkpoint.resume_config(stopped, task, compose_config(*overrides, *task)), stopped, log=QUIET)
    summary = json.loads((stopped / "summary.json").read_text())
    assert summary["cpu"] == "EPYC, 2 cores, avx2, resumed at EPYC, 2 cores, avx2/avx512f"
