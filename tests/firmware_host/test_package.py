"""The package as the entry points use it: importing changes nothing, ``main`` sets one
BLAS thread before numpy loads, ``python -m`` runs both daemons."""

from __future__ import annotations

import os
import subprocess
import sys

from .conftest import REPO

BLAS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _python(code: str) -> str:
    env = {k: v for k, v in os.environ.items() if k not in BLAS}
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                       text=True, timeout=60, env={**env, "PYTHONPATH": str(REPO)})
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_importing_changes_no_environment_and_loads_no_numpy():
    out = _python("import os, sys; before = dict(os.environ)\n"
                  "import firmware_host, firmware_host.capture, firmware_host.receive\n"
                  "print(dict(os.environ) == before, 'numpy' in sys.modules)")
    assert out == "True False"


def test_main_sets_one_blas_thread_before_numpy():
    """(Importing the package loads no numpy, above; ``main`` sets the threads first.)"""
    out = _python("import contextlib, io, os, sys\n"
                  "import firmware_host.capture as capture\n"
                  "with contextlib.suppress(SystemExit), \\\n"
                  "        contextlib.redirect_stdout(io.StringIO()):\n"
                  "    capture.main(['--help'])\n"
                  f"print([os.environ[v] for v in {BLAS!r}], 'numpy' in sys.modules)")
    assert out == "['1', '1', '1'] True"


def test_both_daemons_run_as_modules():
    for module in ("firmware_host.capture", "firmware_host.receive"):
        r = subprocess.run([sys.executable, "-m", module, "--help"], cwd=REPO,
                           capture_output=True, text=True, timeout=60,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
        assert r.returncode == 0 and "--check-config" in r.stdout, r.stderr
