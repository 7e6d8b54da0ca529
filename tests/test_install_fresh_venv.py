"""`pip install` of posebench (no extras) into a fresh venv without torch gives a working scorer:
published tables, score, table and plot work there, and every `reponet` command names the
missing package in one line.

The package is built as a wheel from a copy of the sources and installed with plain pip into a
new `python -m venv`. Its runtime dependencies (numpy, scipy, pandas, matplotlib, ...; no torch,
onnx or pytest) are linked in from the running environment before the install, so that the
test needs no network and takes seconds: pip then checks with `--no-index` that they satisfy
the package's requirements. With POSEBENCH_INSTALL_FROM_INDEX=1 pip fetches them from the
configured package index instead (what a user does; about 5 minutes on the loaded CI machine).

The wheel is built with ``setup.py``, so it carries the optional compiled IoU kernel where a C
compiler exists (checked to load and agree with the numpy path in the venv), and a build with no
working compiler still succeeds without it.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "metrics", "posebench",
           "baselines", "reponet")
EXTRAS = ("torch", "onnx", "onnxruntime")


def _runtime_distributions() -> list:
    """The installed distributions posebench needs at run time (its requirements, recursively,
    markers evaluated, no extras)."""
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    return _distributions(deps)


def _distributions(requirements) -> list:
    """The installed distributions of ``requirements`` (strings) and theirs, recursively."""
    from packaging.requirements import Requirement

    todo = [Requirement(d) for d in requirements]
    seen: dict = {}
    while todo:
        req = todo.pop()
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        key = req.name.lower().replace("_", "-")
        if key in seen:
            continue
        dist = metadata.distribution(req.name)
        seen[key] = dist
        todo.extend(Requirement(r) for r in (dist.requires or []))
    return list(seen.values())


def _link_distribution(dist, site: Path) -> None:
    """Make ``dist`` importable in ``site`` (symlinks to its top-level entries)."""
    tops = {Path(str(f)).parts[0] for f in (dist.files or []) if not str(f).startswith("..")}
    for top in tops:
        src = Path(dist.locate_file(top))
        dst = site / top
        if src.exists() and not dst.exists() and top != "__pycache__":
            dst.symlink_to(src)


def _copy_sources(base: Path) -> Path:
    """A copy of the package's sources (no built extension, no bytecode) under ``base``."""
    src = base / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "*.so", "*.pyd")
    for name in SOURCES:
        p = REPO / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=ignore, symlinks=False)
        else:
            shutil.copy2(p, src / name)
    return src


def _has_c_compiler() -> bool:
    import sysconfig

    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    return shutil.which(cc) is not None


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    base = tmp_path_factory.mktemp("install")
    src = _copy_sources(base)
    wheels = base / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(wheels), str(src)], check=True, capture_output=True)
    (wheel,) = wheels.glob("posebench-*.whl")
    env_dir = base / "venv"
    from_index = os.environ.get("POSEBENCH_INSTALL_FROM_INDEX") == "1"
    subprocess.run([sys.executable, "-m", "venv", *([] if from_index else ["--without-pip"]),
                    str(env_dir)], check=True)
    py = env_dir / "bin" / "python"
    if from_index:
        cmd = [str(py), "-m", "pip", "install", "-q", str(wheel)]
    else:
        site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                                    "['purelib'])"], check=True, capture_output=True,
                                   text=True).stdout.strip())
        for dist in _runtime_distributions():
            assert dist.metadata["Name"].lower() not in EXTRAS
            _link_distribution(dist, site)
        cmd = [sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-index",
               str(wheel)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return env_dir


def _run(venv, args, cwd):
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV") and not k.startswith("POSEBENCH_")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_installed_without_torch_from_the_wheel(venv, tmp_path):
    r = _run(venv, [str(venv / "bin" / "python"), "-c",
                    "import posebench, metrics, baselines; print(posebench.__file__)"], tmp_path)
    assert r.returncode == 0 and r.stdout.strip().startswith(str(venv)), r.stdout + r.stderr
    for name in EXTRAS + ("pytest",):
        r = _run(venv, [str(venv / "bin" / "python"), "-c", f"import {name}"], tmp_path)
        assert r.returncode == 1 and "ModuleNotFoundError" in r.stderr, name


_KERNEL_CHECK = """
import os, numpy as np, metrics.iou as m, metrics.kernels as k
K = m._kernel()
S = k.load("_kernels_c")
print("kernel", None if K is None else K.__file__, None if S is None else S.__file__)
R = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
a = m.iou_3d(np.eye(3), np.zeros(3), np.ones(3), R, np.full(3, 0.1), np.array([1.0, 2.0, 0.5]))
print("value", repr(float(a)))
"""


@pytest.mark.skipif(not _has_c_compiler(), reason="no C compiler: the wheel is built without "
                    "the optional kernel")
def test_wheel_carries_the_compiled_iou_kernel(venv, tmp_path):
    """The optional extensions (IoU; matching and AP rows) are built into the wheel and load
    from the install; the IoU kernel and the numpy path give the same value there."""
    r = _run(venv, [str(venv / "bin" / "python"), "-c", _KERNEL_CHECK], tmp_path)
    assert r.returncode == 0, r.stderr
    kern, val = r.stdout.split("\n")[:2]
    _, iou_so, scoring_so = kern.split()
    assert iou_so.startswith(str(venv)) and "_iou_c" in iou_so, kern
    assert scoring_so.startswith(str(venv)) and "_kernels_c" in scoring_so, kern
    env_numpy = {**os.environ, "POSEBENCH_IOU_KERNEL": "numpy"}
    r2 = subprocess.run([str(venv / "bin" / "python"), "-c", _KERNEL_CHECK], cwd=tmp_path,
                        env={k: v for k, v in env_numpy.items() if k != "PYTHONPATH"},
                        capture_output=True, text=True, timeout=300)
    kern2, val2 = r2.stdout.split("\n")[:2]
    assert kern2.startswith("kernel None "), r2.stdout + r2.stderr
    assert abs(float(val.split()[1]) - float(val2.split()[1])) <= 1e-12, (val, val2)


def test_build_goes_on_without_a_c_compiler(tmp_path):
    """With no working C compiler the optional extension is skipped, not fatal: the wheel
    builds, carries no compiled module, and ``metrics.iou`` then uses its numpy path."""
    src = _copy_sources(tmp_path)
    env = {**os.environ, "CC": str(tmp_path / "no-such-cc"), "LDSHARED": str(tmp_path / "no-ld")}
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          "--no-build-isolation", "-q", "-w", str(tmp_path / "w"), str(src)],
                         env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    (wheel,) = (tmp_path / "w").glob("posebench-*.whl")
    import zipfile

    names = zipfile.ZipFile(wheel).namelist()
    assert "metrics/iou.py" in names
    assert not [n for n in names if n.endswith((".so", ".pyd"))], names


def test_published_tables_ship_with_the_package(venv, tmp_path):
    r = _run(venv, ["posebench", "table", "--published", "reponet-wild6d"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "RePoNet" in r.stdout and "IoU50" in r.stdout
    # the footer names the CSV where this install has it (no results/ folder here)
    assert "(reponet-wild6d.csv in the installed package's posebench/data/published/)" in r.stdout
    assert "results/published" not in r.stdout
    r = _run(venv, [str(venv / "bin" / "python"), "-c",
                    "from posebench.cli.demo import site_hint; print(site_hint())"], tmp_path)
    assert r.stdout.strip() == "a site of other boards: `posebench site --boards DIR --out SITE`"
    r = _run(venv, [str(venv / "bin" / "python"), "-c",
                    "import reponet.prior as p; print(sorted(x.name for x in "
                    "p.RELEASE_DIR.iterdir()))"], tmp_path)
    assert r.returncode == 0 and "mug.obj" in r.stdout and "LICENSE" in r.stdout, r.stderr
    lic = list((venv / "lib").glob("python3*/site-packages/posebench-*.dist-info/**/LICENSE*"))
    assert lic and "posebench contributors" in lic[0].read_text()


def test_score_table_plot_in_the_fresh_venv(venv, tmp_path):
    from test_datasets_wild6d import standard_test_set

    from posebench.datasets import load_eval_set
    from posebench.formats.predictions import write_predictions
    from posebench.records import BoxTable

    root = tmp_path / "test_set"
    standard_test_set(root)
    (tmp_path / "empty").mkdir()
    g = load_eval_set("wild6d", tmp_path / "empty", data_root=root).gt
    rng = np.random.default_rng(0)
    write_predictions(tmp_path / "preds", BoxTable.from_poses(
        g.image_id, g.category, g.R, g.t + rng.normal(scale=0.01, size=g.t.shape), g.size,
        score=rng.uniform(size=len(g))), meta={"dataset": "wild6d", "method": "noisy-gt"})
    r = _run(venv, ["posebench", "validate", "preds", "--dataset", "wild6d", "--data-root",
                    "test_set"], tmp_path)
    assert r.returncode == 0 and "OK: no problems" in r.stdout, r.stdout + r.stderr
    r = _run(venv, ["posebench", "score", "preds", "--dataset", "wild6d", "--data-root",
                    "test_set", "--out", "s.json", "--jobs", "1"], tmp_path)
    assert r.returncode == 0 and (tmp_path / "s.json").is_file(), r.stderr
    r = _run(venv, ["posebench", "table", "s.json"], tmp_path)
    assert r.returncode == 0 and "noisy-gt" in r.stdout, r.stderr
    r = _run(venv, ["posebench", "plot", "s.json", "--out", "figs"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert any((tmp_path / "figs").rglob("*.png")) and any((tmp_path / "figs").rglob("*.pdf"))


@pytest.mark.parametrize("argv,missing", [
    (["train", "--labelled", "x", "--category", "mug", "--out", "run"], "torch"),
    (["export", "--checkpoint", "run", "--out", "m.onnx"], "torch"),
    (["predict", "--checkpoint", "run", "--dataset", "wild6d", "--data-root", "x", "--out",
      "p"], "onnxruntime"),
    (["predict", "--checkpoint", "run", "--dataset", "wild6d", "--data-root", "x", "--out",
      "p", "--engine", "torch"], "torch"),
])
def test_reponet_without_the_extra_is_one_line(venv, tmp_path, argv, missing):
    r = _run(venv, ["reponet", *argv], tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("reponet: error: ") and f"'{missing}'" in line
    assert 'pip install "posebench[reponet]"' in line


def test_shipped_reponet_runs_from_the_wheel_with_onnx_and_no_torch(venv, tmp_path):
    """The wheel carries the shipped models; with the `reponet-onnx` packages (onnx,
    onnxruntime and what they need, linked into a folder on PYTHONPATH) and no torch,
    `posebench baseline reponet` predicts, and the hash check runs on the installed files."""
    extra = tmp_path / "onnx-site"
    extra.mkdir()
    for dist in _distributions(["onnx", "onnxruntime"]):
        assert dist.metadata["Name"].lower() != "torch"
        _link_distribution(dist, extra)
    from posebench.tools.synth.generate import generate

    generate(tmp_path / "data", "wild", "test", videos=1, frames=2, categories=["bowl", "mug"],
             image_size=(120, 160), progress=False, seed=5)
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV") and not k.startswith("POSEBENCH_")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", PYTHONPATH=str(extra))
    r = subprocess.run([str(venv / "bin" / "posebench"), "baseline", "reponet", "--dataset", "synth",
                        "--data-root", "data/test_set", "--out", "preds", "--quiet"], cwd=tmp_path,
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 predictions on 4 frames" in r.stdout
    meta = (tmp_path / "preds" / "meta.json").read_text()
    assert '"engine": "onnx"' in meta
    r = subprocess.run([str(venv / "bin" / "python"), "-c", "import torch"], cwd=tmp_path,
                       capture_output=True, text=True, env=env)
    assert r.returncode == 1 and "ModuleNotFoundError" in r.stderr
