"""Helpers shared by the process-level tests: run the CLI, load and compare recordings."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

RRMPC = [sys.executable, "-m", "rrmpc.orchestrator"]


def rrmpc(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """`rrmpc ARGS` as a subprocess, no stdin, output captured."""
    return subprocess.run([*RRMPC, *args], capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def assert_identical(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    """Same arrays, dtypes, shapes and bits (NaN equal to NaN)."""
    assert sorted(a) == sorted(b)
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        assert a[key].shape == b[key].shape, key
        assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), f"{key} differs"
