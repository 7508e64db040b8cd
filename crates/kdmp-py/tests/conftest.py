"""Shared fixtures: small synthetic demos, a quick training configuration, the `kdmp` binary."""

from __future__ import annotations

import os
import pathlib
import subprocess

import numpy as np
import pytest

import kdmp

WORKSPACE = pathlib.Path(__file__).resolve().parents[3]

# A quick profile: the default architecture (so the CLI and Python paths are the real ones) and
# a short budget; tests compare the two paths, not accuracy.
EPOCHS = 150
DELAYS = 5


def reach(n: int, samples: int, phase: float = 0.0) -> np.ndarray:
    """A smooth n-D reaching motion that ends at rest at the origin, shape (samples, n)."""
    s = np.linspace(0.0, 1.0, samples)[:, None]
    k = np.arange(1, n + 1)[None, :]
    start = np.cos(0.7 * k + phase) * (1.0 + 0.1 * k)
    bump = 0.3 * np.sin(np.pi * s) * np.sin(1.3 * k + phase)
    return (1.0 - (3 * s**2 - 2 * s**3)) * start + bump * (1.0 - s)


@pytest.fixture(scope="session")
def demos2() -> list:
    return [reach(2, 80, 0.0), reach(2, 80, 0.4)]


@pytest.fixture(scope="session")
def model2(demos2):
    """A 2-D model trained from Python (no out: a temporary directory)."""
    return kdmp.train(demos2, delays=DELAYS, epochs=EPOCHS, seed=3, progress=False, dt=0.01)


@pytest.fixture(scope="session")
def kdmp_bin() -> pathlib.Path:
    """The `kdmp` CLI binary: $KDMP_BIN, else the workspace's target/debug/kdmp (built by
    `cargo test --workspace` or `cargo build -p kdmp-cli`)."""
    path = pathlib.Path(os.environ.get("KDMP_BIN", WORKSPACE / "target" / "debug" / "kdmp"))
    if not path.exists():
        pytest.fail(
            f"the kdmp binary {path} is missing: run `cargo build -p kdmp-cli` or set KDMP_BIN"
        )
    return path


@pytest.fixture(scope="session")
def run_kdmp(kdmp_bin):
    """Runs the CLI; returns the completed process (stdout, stderr, returncode)."""

    def run(*args, check: bool = True) -> subprocess.CompletedProcess:
        p = subprocess.run(
            [str(kdmp_bin), *map(str, args)], capture_output=True, text=True, timeout=600
        )
        if check and p.returncode != 0:
            raise AssertionError(f"kdmp {' '.join(map(str, args))} failed:\n{p.stderr}")
        return p

    return run


def write_csv(path: pathlib.Path, x: np.ndarray, dt: float) -> pathlib.Path:
    """A CLI demo file `t,x1,...,xn` with exact (repr) values."""
    n = x.shape[1]
    lines = ["t," + ",".join(f"x{i + 1}" for i in range(n))]
    for j, row in enumerate(x):
        lines.append(",".join([repr(j * dt)] + [repr(float(v)) for v in row]))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="session")
def lasa_dir() -> pathlib.Path:
    """The LASA cache (fetched and verified on first use by kdmp.lasa.load)."""
    d = os.environ.get("KDMP_DATA_DIR")
    return pathlib.Path(d) if d else WORKSPACE / "datasets" / "lasa"
