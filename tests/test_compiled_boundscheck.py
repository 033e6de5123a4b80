"""The compiled kernels never index outside their arrays: their tests run again with numba's bounds checks on
(an out-of-bounds access then raises IndexError instead of reading or corrupting memory)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def test_kernels_pass_their_tests_with_bounds_checks(tmp_path):
    env = {**os.environ, "NUMBA_BOUNDSCHECK": "1", "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    files = [str(TESTS / "test_compiled.py"), str(TESTS / "test_compiled_neighbors.py")]
    out = subprocess.run(
        # One process: it runs inside one of the suite's workers already.
        [sys.executable, "-m", "pytest", "-q", "-x", "-n", "0", "-p", "no:cacheprovider", *files],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert " passed" in out.stdout and "failed" not in out.stdout
