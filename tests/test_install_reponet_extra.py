"""`reponet` commands without the reponet extra's packages: one line naming the missing package
and `pip install "posebench[reponet]"`, exit 2, no traceback. Simulated here by a subprocess
whose import system refuses the package (the fresh-venv test checks a real install without
torch)."""
from __future__ import annotations

import subprocess
import sys

import pytest

BLOCKER = """
import sys
class Block:
    def __init__(self, names):
        self.names = set(names)
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.names:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, Block(sys.argv[1].split(",")))
from reponet.cli import main
sys.exit(main(sys.argv[2:]))
"""

TRAIN = ["train", "--labelled", "x", "--category", "mug", "--out", "run"]
EXPORT = ["export", "--checkpoint", "run", "--out", "m.onnx"]
PREDICT = ["predict", "--checkpoint", "run", "--dataset", "wild6d", "--data-root", "x", "--out",
           "p"]


@pytest.mark.parametrize("blocked,argv,named", [
    ("torch", TRAIN, "torch"),
    ("torch", EXPORT, "torch"),
    ("onnx", EXPORT, "onnx"),
    ("onnxruntime", EXPORT, "onnxruntime"),
    ("onnxruntime", PREDICT, "onnxruntime"),
    ("torch", PREDICT + ["--engine", "torch"], "torch"),
    ("torch,onnx,onnxruntime", TRAIN, "torch"),
])
def test_missing_package_is_named_in_one_line(tmp_path, blocked, argv, named):
    r = subprocess.run([sys.executable, "-c", BLOCKER, blocked, *argv], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line == (f"reponet: error: `reponet {argv[0]}` needs the Python package '{named}', "
                    'which is not installed; install the reponet extra: '
                    'pip install "posebench[reponet]"')


def test_a_missing_module_found_on_import_is_named_too(tmp_path):
    """A module of the extra imported inside the command (not checked up front) is caught as
    well: an ONNX model needs no torch, a .pt checkpoint does."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"not really")
    r = subprocess.run([sys.executable, "-c", BLOCKER, "torch", *PREDICT], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "'torch'" in lines[0] and 'pip install "posebench[reponet]"' in lines[0]


def test_other_missing_modules_keep_their_traceback(tmp_path):
    """Only the extra's packages are turned into the install hint; anything else is a bug."""
    r = subprocess.run([sys.executable, "-c", BLOCKER, "numpy", *EXPORT], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "Traceback" in r.stderr and "posebench[reponet]" not in r.stderr
