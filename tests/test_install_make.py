"""The Makefile's install targets: `make demo` installs the package without extras (no torch,
onnx or pytest: the demo needs none), `make test` installs the rest with torch pinned first, as
its CPU build (a local wheel, else PyTorch's CPU index). Read from `make -n` (nothing is run) on
a venv path that does not exist, or run with a stand-in python that only logs its calls."""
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


CPU_INDEX = "https://download.pytorch.org/whl/cpu"


def test_test_installs_torch_pinned_first_then_the_extras(tmp_path):
    installs = _plan("test", tmp_path)
    torch = [i for i, ln in enumerate(installs) if "torch" in ln]
    extras = [i for i, ln in enumerate(installs) if ".[test,reponet]" in ln]
    assert torch and extras and torch[-1] < extras[0]
    # every torch request names the CPU build: pip can never pick the CUDA wheel of 2.13.0
    assert all('"torch==2.13.0+cpu"' in installs[i] for i in torch), installs
    assert not any(ln.count("torch==") != ln.count("torch==2.13.0+cpu") for ln in installs)
    # the one that reaches out to an index uses PyTorch's CPU wheel index only
    indexed = [installs[i] for i in torch if "index-url" in installs[i]]
    assert len(indexed) == 1 and f'--index-url "{CPU_INDEX}"' in indexed[0], installs
    assert "extra-index-url" not in indexed[0]


def test_torch_index_and_version_can_be_overridden(tmp_path):
    r = subprocess.run(["make", "-n", "-C", str(REPO), "install", f"VENV={tmp_path / 'v'}",
                        "TORCH_INDEX=https://mirror.example/cpu", "TORCH_VERSION=2.14.1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert '--index-url "https://mirror.example/cpu"' in r.stdout and CPU_INDEX not in r.stdout
    assert '"torch==2.14.1+cpu"' in r.stdout and "2.13.0" not in r.stdout


FAKE_PYTHON = """#!/bin/sh
echo "$*" >> "$FAKE_LOG"
case "$*" in
  *--dry-run*) [ "$FAKE_LOCAL_WHEEL" = 1 ] ;;
  *index-url*) [ "$FAKE_INDEX_UP" = 1 ] ;;
  *) exit 0 ;;
esac
"""


@pytest.mark.parametrize("local,index_up", [(True, True), (True, False), (False, True),
                                            (False, False)])
def test_install_takes_a_local_cpu_wheel_else_the_cpu_index(tmp_path, local, index_up):
    """``make install`` run for real with a stand-in python that logs each call: a local
    ``torch==2.13.0+cpu`` wheel (the ``--no-index`` probe finds it) is installed from the usual
    sources; without one, from the CPU index; neither: make fails, saying so."""
    import os

    venv = tmp_path / "v"
    (venv / "bin").mkdir(parents=True)
    fake = venv / "bin" / "python"
    fake.write_text(FAKE_PYTHON)
    fake.chmod(0o755)
    log = tmp_path / "log"
    env = dict(os.environ, FAKE_LOG=str(log), FAKE_LOCAL_WHEEL=str(int(local)),
               FAKE_INDEX_UP=str(int(index_up)))
    r = subprocess.run(["make", "-s", "-C", str(REPO), "install", f"VENV={venv}"], env=env,
                       capture_output=True, text=True, timeout=60)
    calls = log.read_text().splitlines()
    assert calls[0] == "-m pip install --quiet -e ."
    assert calls[1] == ("-m pip install --quiet --dry-run --no-index --no-deps "
                        "torch==2.13.0+cpu")
    if local:
        assert r.returncode == 0, r.stderr
        assert calls[2:] == ["-m pip install --quiet torch==2.13.0+cpu",
                             "-m pip install --quiet -e .[test,reponet]"]
    elif index_up:
        assert r.returncode == 0, r.stderr
        assert calls[2:] == [f"-m pip install --quiet torch==2.13.0+cpu --index-url {CPU_INDEX}",
                             "-m pip install --quiet -e .[test,reponet]"]
    else:
        assert r.returncode != 0
        assert calls[2:] == [f"-m pip install --quiet torch==2.13.0+cpu --index-url {CPU_INDEX}"]
        assert (f"no local torch==2.13.0+cpu wheel and none from {CPU_INDEX}: give pip one or "
                "set TORCH_INDEX") in r.stdout
    assert (venv / ".installed").exists() == (local or index_up)
