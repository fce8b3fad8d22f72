"""Provenance of a run: "-dirty" means the code that makes its numbers differs from the commit, nothing else."""

import subprocess

from susacer_jax.run.provenance import CODE_PATHS, REPO, code_version


def _git(repo, *args):
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


def test_dirty_counts_the_code_not_results_or_docs(tmp_path):
    repo = tmp_path / "repo"
    for name in ("susacer_jax/agent.py", "configs/config.yaml", "results/run/evaluations.csv", "docs/results.md"):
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
    (repo / "configs/config.yaml").write_text("2\n")
    assert code_version(repo) == clean + "-dirty"
    _git(repo, "checkout", "--", "configs/config.yaml")
    (repo / "susacer_jax/new.py").write_text("x = 1\n")
    assert code_version(repo) == clean + "-dirty"
    assert code_version(tmp_path / "not_a_repo") == "unknown"


def test_the_default_checkout_is_the_one_holding_the_code_paths():
    """code_version() with no argument asks git about REPO; were REPO a folder below the checkout's root, the
    CODE_PATHS would name nothing there and no run would ever read "-dirty"."""
    assert (REPO / "pyproject.toml").is_file()
    assert all((REPO / path).exists() for path in CODE_PATHS)
