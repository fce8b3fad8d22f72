"""The package installs anywhere: a wheel built from the checkout and installed into a fresh virtual environment
trains, evaluates and reports from a folder outside the checkout, finding its configs through package resources,
and its provenance says it is not a git checkout."""

import json
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from conftest import TINY

REPO = Path(__file__).resolve().parents[1]


def _run(python: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run([str(python), *args], cwd=cwd, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"{args}: {done.stderr[-3000:]}"
    return done


@pytest.mark.slow  # builds a wheel and a virtual environment, then trains
def test_a_wheel_outside_the_checkout_trains_evaluates_and_reports(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w",
                    str(wheels), str(REPO)], check=True, capture_output=True, timeout=600)
    (wheel,) = wheels.glob("susacer_jax-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    # The dependencies are this environment's (a path line, so its editable install of the checkout is not taken).
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", str(wheel)],
                   check=True, capture_output=True, timeout=600)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = _run(python, "-c", "import susacer_jax.paths as p; print(p.__file__); print(p.config_dir())",
                 cwd=elsewhere).stdout.split()
    assert all(Path(w).is_relative_to(site) for w in where), where
    assert (Path(where[1]) / "config.yaml").is_file() and (Path(where[1]) / "campaign" / "paper_reduced.yaml").is_file()

    _run(python, "-m", "susacer_jax.train", *TINY, "hydra.run.dir=run", cwd=elsewhere)
    summary = json.loads((elsewhere / "run" / "summary.json").read_text())
    assert summary["env_steps"] == 1200 and summary["code"] == "not a git checkout"
    evaluated = _run(python, "-m", "susacer_jax.evaluate", "run", "--episodes", "1", cwd=elsewhere)
    assert "return" in evaluated.stdout
    reported = _run(python, "-m", "susacer_jax.report", "run", "--out", "report", cwd=elsewhere)
    assert "1 runs" in reported.stdout and (elsewhere / "report" / "results.md").is_file()
    # A campaign name resolves to the packaged file; --status runs nothing.
    status = _run(python, "-m", "susacer_jax.campaign", "paper_reduced", "--status", cwd=elsewhere)
    assert "campaign paper_reduced" in status.stdout and str(elsewhere / "results" / "paper_reduced") in status.stdout
