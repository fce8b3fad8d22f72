"""Where a result came from: the code's commit, the CPU, the date. Written into every run's summary.json, so a
table built from committed runs can say, for every number, which code and machine produced it."""

import datetime
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]  # the checkout: susacer_jax/run/provenance.py is two folders down


# The vector extensions that change a CPU's float results: XLA's CPU runtime picks its kernels by them, so the same
# program on the same inputs rounds differently (in the last digits) on an AVX2 and an AVX-512 machine.
VECTOR_EXTENSIONS = ("avx2", "avx512f", "amx_tile")


def _cpuinfo() -> tuple[dict[str, str], str] | None:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
    return {key.strip(): value.strip() for key, value in fields.items()}, text


def cpu_extensions() -> list[str]:
    """Which of VECTOR_EXTENSIONS this CPU has (empty where /proc/cpuinfo is missing)."""
    info = _cpuinfo()
    flags = set(info[0].get("flags", "").split()) if info else set()
    return [name for name in VECTOR_EXTENSIONS if name in flags]


def cpu_description() -> str:
    """"<model name>, <cores> cores, <vector extensions>" from /proc/cpuinfo ("unknown" where it is missing)."""
    info = _cpuinfo()
    if info is None:
        return "unknown"
    fields, text = info
    cores = text.count("processor\t:")
    return f"{fields.get('model name', 'unknown')}, {cores} cores, {'/'.join(cpu_extensions()) or 'no avx2'}"


# What makes a run's numbers: a change here marks the run "-dirty". Results, docs, tests and benchmarks do not: a
# campaign's own run folders are tracked files that change while it runs, and a docs edit beside it changes nothing.
CODE_PATHS = ("susacer_jax", "envs", "hydra_plugins", "pyproject.toml")  # the configs are in susacer_jax/


def code_version(repo: Path = REPO) -> str:
    """The checkout's commit (short hash), with "-dirty" when the code (CODE_PATHS: tracked changes and new files)
    differs from it; "not a git checkout" for an installed package (``repo`` is not the top of a git work tree),
    "unknown" where git itself is missing.

    A dirty tree is common while a long campaign runs beside development: the golden runs (tests/test_golden.py)
    are what keep such runs' numbers those of the commit."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=30,
                              check=True).stdout.strip()

    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() != Path(repo).resolve():
            return "not a git checkout"
        commit = git("rev-parse", "--short=10", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=normal", "--", *CODE_PATHS))
    except subprocess.CalledProcessError:
        return "not a git checkout"
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("-dirty" if dirty else "")


def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def resumed_code(before: str | None, current: str) -> str:
    """The code (or the CPU) of a run whose earlier part ran ``before`` (None: its checkpoint predates this record)
    and which resumes under ``current``: "<before>, resumed at <current>" where the two differ, so a summary names
    every version that made its numbers, and every CPU (a resume on a CPU of other vector extensions continues with
    other roundings: ``VECTOR_EXTENSIONS``)."""
    before = "not recorded" if before is None else before
    last = before.rsplit("resumed at ", 1)[-1]
    return before if last == current else f"{before}, resumed at {current}"


def provenance(code: str, cpu: str | None = None) -> dict[str, str]:
    """{"code": ``code``, "cpu": ``cpu`` (default: this CPU), "finished": UTC time} of a run ending now.

    ``code`` is taken when the run starts (``code_version()``, then ``resumed_code`` at each resume), not here: a
    commit made while a run goes on changes nothing the run computes, and at its end would name code it never ran."""
    return {"code": code, "cpu": cpu_description() if cpu is None else cpu, "finished": now()}
