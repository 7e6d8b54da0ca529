"""The scoring path must import without torch, importing must do no work, and the layers hold.

Layers (checked by parsing every source file, module-level and function-level imports, absolute
and relative, and ``importlib.import_module("...")`` / ``__import__("...")`` with a literal):

- ``metrics`` imports nothing of ours;
- ``posebench`` (everything but ``posebench/cli/`` and ``posebench/__main__.py``) imports only
  ``metrics`` and ``posebench`` itself, never its command line;
- ``baselines`` and ``reponet`` (the methods) import ``metrics`` and ``posebench``, never each other;
- only ``posebench/cli/`` (and ``posebench/__main__.py``) imports the method packages.
"""
import ast
import subprocess
import sys
import textwrap
from pathlib import Path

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
    "posebench.runner",
    "posebench.datasets.frames",
    "posebench.formats.nocs_pkl_convert",
    "baselines.run",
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


# ---------------------------------------------------------------------------------- layering

ROOT = Path(__file__).resolve().parents[1]
OURS = ("metrics", "posebench", "baselines", "reponet")
#: layer -> the layers it may import.
ALLOWED = {
    "metrics": {"metrics"},
    "posebench": {"metrics", "posebench"},
    "baselines": {"metrics", "posebench", "posebench.cli", "baselines"},
    "reponet": {"metrics", "posebench", "posebench.cli", "reponet"},
    "posebench.cli": {"metrics", "posebench", "posebench.cli", "baselines", "reponet"},
}


def _layer_of_module(module: str) -> str | None:
    """The layer of a dotted module name of ours (``None``: not ours)."""
    parts = module.split(".")
    if parts[0] not in OURS:
        return None
    if parts[0] == "posebench" and len(parts) > 1 and parts[1] in ("cli", "__main__"):
        return "posebench.cli"
    return parts[0]


def _module_name(path: Path, root: Path) -> tuple[str, bool]:
    """``(dotted module name, is a package __init__)`` of a source file under ``root``."""
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    return ".".join(parts), is_pkg


def _imports(tree: ast.AST, module: str, is_pkg: bool):
    """``(line, imported module, source text)`` of every import in ``tree``, relative ones resolved."""
    package = module if is_pkg else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, f"import {a.name}"
        elif isinstance(node, ast.ImportFrom):
            names = ", ".join(a.name for a in node.names)
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                target = ".".join(base + ([node.module] if node.module else []))
                src = f"from {'.' * node.level}{node.module or ''} import {names}"
                if not node.module:  # ``from . import x``: each name may be a module
                    for a in node.names:
                        yield node.lineno, f"{target}.{a.name}", src
                    continue
            else:
                target, src = node.module, f"from {node.module} import {names}"
            yield node.lineno, target, src
        elif isinstance(node, ast.Call) and node.args:
            f = node.func
            fname = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            arg = node.args[0]
            if fname in ("import_module", "__import__") and isinstance(arg, ast.Constant) \
                    and isinstance(arg.value, str):
                yield node.lineno, arg.value, f"{fname}({arg.value!r})"


def layering_violations(root: Path) -> list[str]:
    """``file:line: import ... -- why`` for every import across the layers' rules under ``root``."""
    out = []
    for top in OURS:
        for path in sorted((root / top).rglob("*.py")) if (root / top).is_dir() else ():
            module, is_pkg = _module_name(path, root)
            layer = _layer_of_module(module)
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for line, target, src in _imports(tree, module, is_pkg):
                other = _layer_of_module(target)
                if other is None or other in ALLOWED[layer]:
                    continue
                others = ", ".join(sorted(ALLOWED[layer] - {layer}))
                rule = (f"may import only {others} (and itself)" if others
                        else "imports nothing of ours")
                out.append(f"{path.as_posix()[len(root.as_posix()) + 1:]}:{line}: {src} -- the "
                           f"{layer} layer {rule}, not {other}")
    return out


def test_layers_hold():
    bad = layering_violations(ROOT)
    assert not bad, "imports across the layers:\n" + "\n".join(bad)


def test_layering_checker_reports_forbidden_imports(tmp_path):
    # The checker must be able to fail: a synthetic tree with one forbidden import of each kind.
    files = {
        "metrics/__init__.py": "import numpy\nfrom metrics.iou import x\n",
        "metrics/iou.py": "def f():\n    from posebench.errors import PosebenchError\n",
        "posebench/__init__.py": "",
        "posebench/ok.py": "import metrics\nfrom posebench.errors import E\nfrom . import records\n",
        "posebench/runner.py": "def run():\n    from baselines.run import PCA_BOX\n",
        "posebench/rel.py": "from .cli import main\n",
        "posebench/dyn.py": "import importlib\nimportlib.import_module('reponet.predict')\n",
        "posebench/cli/__init__.py": "from baselines import run\nimport reponet.predict\n",
        "posebench/cli/sub/x.py": "from ...datasets import frames\n",
        "baselines/__init__.py": "",
        "baselines/pca.py": "import posebench.runner\nclass A:\n    def m(self):\n"
                            "        import reponet.data\n",
        "reponet/__init__.py": "",
        "reponet/data.py": "from posebench.datasets.frames import FrameFailure\n"
                           "from baselines.observation import read_depth\n",
        "reponet/cli.py": "from posebench.cli import run_cli\n",
    }
    for name, text in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    bad = layering_violations(tmp_path)
    print("\n".join(bad))
    where = sorted(b.split(" -- ")[0] for b in bad)
    assert where == sorted([
        "metrics/iou.py:2: from posebench.errors import PosebenchError",
        "posebench/runner.py:2: from baselines.run import PCA_BOX",
        "posebench/rel.py:1: from .cli import main",
        "posebench/dyn.py:2: import_module('reponet.predict')",
        "baselines/pca.py:4: import reponet.data",
        "reponet/data.py:2: from baselines.observation import read_depth",
    ]), bad
    assert any("the metrics layer imports nothing of ours, not posebench" in b for b in bad)
    assert any(b.endswith("not baselines") and b.startswith("reponet/data.py:2") for b in bad)
