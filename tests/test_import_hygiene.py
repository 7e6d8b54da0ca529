"""The scoring path must import without torch, and importing must do no work."""
import subprocess
import sys
import textwrap

import pytest

BLOCK_TORCH = textwrap.dedent(
    """
    import sys
    class _Block:
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch.") or name == "onnxruntime":
                raise ImportError("torch is blocked in this test")
            return None
    sys.meta_path.insert(0, _Block())
    """
)


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCK_TORCH + textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("module", [
    "metrics",
    "posebench",
    "posebench.cli",
    "posebench.records",
    "posebench.errors",
])
def test_imports_without_torch(module):
    r = _run(f"import {module}")
    assert r.returncode == 0, r.stderr


def test_cli_help_without_torch():
    r = _run("from posebench.cli import build_parser; build_parser().format_help()")
    assert r.returncode == 0, r.stderr


def test_blocker_really_blocks():
    # The harness above must be able to fail: importing torch under it raises.
    r = _run("import torch")
    assert r.returncode != 0 and "blocked" in r.stderr


def test_metrics_import_does_not_pull_heavy_modules():
    r = _run(
        """
        import metrics, sys
        heavy = [m for m in ("torch", "matplotlib", "pandas", "trimesh", "cv2") if m in sys.modules]
        assert not heavy, heavy
        """
    )
    assert r.returncode == 0, r.stderr
