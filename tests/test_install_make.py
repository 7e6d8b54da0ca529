"""The Makefile's install targets: `make demo` installs the package without extras (no torch,
onnx or pytest: the demo needs none), `make test` installs the rest with torch pinned first.
Read from `make -n` (nothing is run) on a venv path that does not exist."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")


def _plan(target, tmp_path):
    r = subprocess.run(["make", "-n", "-C", str(REPO), target, f"VENV={tmp_path / 'v'}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    # what follows "pip install" (the venv path holds the test's name)
    return [ln.split("pip install", 1)[1].strip() for ln in r.stdout.splitlines()
            if "pip install" in ln]


def test_demo_installs_no_extras(tmp_path):
    installs = _plan("demo", tmp_path)
    assert installs and all(ln.rstrip().endswith("-e .") for ln in installs), installs
    assert not any(w in " ".join(installs) for w in ("torch", "onnx", "pytest", "[test", "reponet"))


def test_test_installs_torch_pinned_first_then_the_extras(tmp_path):
    installs = _plan("test", tmp_path)
    torch = [i for i, ln in enumerate(installs) if "torch" in ln]
    extras = [i for i, ln in enumerate(installs) if ".[test,reponet]" in ln]
    assert torch and extras and torch[0] < extras[0]
    assert '"torch==2.13.0"' in installs[torch[0]]
