"""Data roots and names through the CLI: --data-root from POSEBENCH_<DATASET>, the
"did you mean" hint for a root one level off, Wild6D test-list paths as image ids, --help."""
from __future__ import annotations

import json

import numpy as np
import pytest

from posebench.cli import main
from posebench.datasets import load_eval_set
from posebench.datasets.ids import canonical_image_id
from posebench.datasets.roots import ENV_VARS, suggest_root
from posebench.formats.predictions import write_predictions
from posebench.records import BoxTable

from test_datasets_wild6d import standard_test_set


@pytest.fixture()
def root(tmp_path):
    r = tmp_path / "Wild6D" / "test_set"
    standard_test_set(r)
    return r


@pytest.fixture()
def preds(root, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    g = load_eval_set("wild6d", empty, data_root=root).gt
    p = tmp_path / "preds"
    write_predictions(p, BoxTable.from_poses(g.image_id, g.category, g.R, g.t, g.size,
                                             score=np.ones(len(g))), meta={"dataset": "wild6d"})
    return p


def _run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("cmd", ["score", "validate"])
def test_data_root_from_the_environment(cmd, root, preds, monkeypatch, capsys):
    argv = [cmd, str(preds), "--dataset", "wild6d"] + (["--quiet", "--jobs", "1"]
                                                       if cmd == "score" else [])
    monkeypatch.delenv("POSEBENCH_WILD6D", raising=False)
    rc, out, err = _run(argv, capsys)
    if cmd == "score":
        assert rc == 2 and "--data-root is required" in err
    else:   # validate without GT checks the predictions alone
        assert rc == 0 and "ground truth not read" in out
    monkeypatch.setenv("POSEBENCH_WILD6D", str(root))
    rc, out, err = _run(argv, capsys)
    assert rc == 0, err
    if cmd == "score":
        rep = json.loads(out)
        assert rep["counts"]["gt"]["total"] == 13 and any("POSEBENCH_WILD6D" in n for n in rep["notes"])
    else:
        assert "13 GT objects" in out and "using $POSEBENCH_WILD6D" in out
    # the flag wins over the variable
    monkeypatch.setenv("POSEBENCH_WILD6D", str(root.parent / "nowhere"))
    rc, out, err = _run(argv + ["--data-root", str(root)], capsys)
    assert rc == 0, err


@pytest.mark.parametrize("cmd", ["score", "validate"])
def test_help_documents_the_variables(cmd, capsys):
    with pytest.raises(SystemExit):
        main([cmd, "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for var in ENV_VARS.values():
        assert f"${var}" in out
    assert "--force-dataset" in out and "--categories" in out


@pytest.mark.parametrize("level", ["parent", "grandparent", "child"])
def test_wrong_level_gets_a_did_you_mean_hint(level, root, preds, capsys):
    given = {"parent": root.parent, "grandparent": root.parent.parent,
             "child": root / "pkl_annotations"}[level]
    for cmd in (["score", "--quiet"], ["validate"]):
        rc, out, err = _run([cmd[0], str(preds), "--dataset", "wild6d", "--data-root",
                             str(given)] + cmd[1:], capsys)
        assert rc == 2
        line = err.strip().splitlines()[-1]
        assert line.startswith("posebench: error: ") and f"did you mean --data-root {root}?" in line


def test_no_hint_when_nothing_near_has_the_layout(tmp_path, preds, capsys):
    (tmp_path / "x" / "y").mkdir(parents=True)
    assert suggest_root("wild6d", tmp_path / "x") is None
    rc, out, err = _run(["score", str(preds), "--dataset", "wild6d", "--data-root",
                         str(tmp_path / "x"), "--quiet"], capsys)
    assert rc == 2 and "did you mean" not in err and len(err.strip().splitlines()) == 1


def test_real275_hint(tmp_path):
    data = tmp_path / "sp" / "data"
    (data / "Real").mkdir(parents=True)
    (data / "Real" / "test_list.txt").write_text("test/scene_1/0000\n")
    assert suggest_root("real275", tmp_path / "sp") == data
    assert suggest_root("real275", tmp_path) == data
    from posebench.datasets.roots import check_root

    check_root("real275", data)            # data/ and data/Real/ are both accepted roots
    check_root("real275", data / "Real")
    with pytest.raises(Exception, match=f"did you mean --data-root {data}"):
        check_root("real275", tmp_path / "sp")


@pytest.mark.parametrize("given", [
    "test_set/bottle/0001/1/images/3.jpg", "bottle/0001/1/images/3.jpg",
    "data/UCSD_POSE_RGBD/test_set/bottle/0001/1/rgbd/0003.jpg", "bottle/0001/1/rgbd/3.png",
    "bottle/0001/1/3", "bottle/0001/1/0003"])
def test_test_list_paths_are_image_ids(given):
    assert canonical_image_id("wild6d", given) == "bottle/0001/1/3"
    assert canonical_image_id("synth", given) == "bottle/0001/1/3"


@pytest.mark.parametrize("bad", ["bottle/0001/images/3.jpg", "bottle/0001/1/depth/3.jpg",
                                 "bottle/0001/1/images/x.jpg", "bottle/0001/1/images/3.txt"])
def test_bad_ids_keep_the_precise_error(bad):
    with pytest.raises(ValueError, match="does not follow the wild6d scheme"):
        canonical_image_id("wild6d", bad)


def test_path_ids_score_like_canonical_ones(root, preds, tmp_path, capsys):
    text = (preds / "predictions.csv").read_text().splitlines()
    out_rows = [text[0]]
    for i, line in enumerate(text[1:]):
        iid, rest = line.split(",", 1)
        cat, obj, seq, frame = iid.split("/")
        iid = (f"test_set/{cat}/{obj}/{seq}/images/{frame}.jpg" if i % 2
               else f"{cat}/{obj}/{seq}/rgbd/{int(frame):04d}.jpg")
        out_rows.append(f"{iid},{rest}")
    alt = tmp_path / "alt"
    alt.mkdir()
    (alt / "predictions.csv").write_text("\n".join(out_rows) + "\n")
    scores = []
    for p in (preds, alt):
        rc, out, err = _run(["score", str(p), "--dataset", "wild6d", "--data-root", str(root),
                             "--quiet", "--jobs", "1"], capsys)
        assert rc == 0, err
        scores.append(json.loads(out))
    assert scores[0]["metrics"] == scores[1]["metrics"]
    assert scores[1]["counts"]["pred"]["total"] == 13
    # a malformed one among them: the usual error naming file, row and field
    (alt / "predictions.csv").write_text("\n".join(out_rows[:2] + [
        "bottle/0001/images/1.jpg," + out_rows[2].split(",", 1)[1]]) + "\n")
    rc, out, err = _run(["score", str(alt), "--dataset", "wild6d", "--data-root", str(root),
                         "--quiet"], capsys)
    assert rc == 2 and "row 2" in err and "image_id" in err and "wild6d scheme" in err


@pytest.mark.slow
def test_demo_scores_reponet_on_the_categories_with_a_model(tmp_path, monkeypatch):
    """`posebench demo --reponet`: the RePoNet row is scored on the categories that have a
    model (here a stand-in predictor with a mug model that predicts the GT), and the log says so;
    the baselines keep every category."""
    import sys
    import types

    from posebench.cli._demo_impl import run_demo
    from posebench.runner import RunReport

    def fake_predict(checkpoint, dataset, data_root, out, **kw):
        empty = tmp_path / "empty-demo"
        empty.mkdir(exist_ok=True)
        g = load_eval_set(dataset, empty, data_root=data_root).gt
        m = g.category == "mug"
        write_predictions(out, BoxTable.from_poses(g.image_id[m], g.category[m], g.R[m], g.t[m],
                                                   g.size[m], score=np.ones(int(m.sum()))),
                          meta={"dataset": dataset, "method": "reponet-semi"})
        return RunReport(label="reponet predict (fake)", dataset=dataset, out=str(out),
                         frames=int(m.sum()), predictions=int(m.sum()),
                         details={"categories": ["mug"]})

    monkeypatch.setitem(sys.modules, "reponet.predict",
                        types.SimpleNamespace(predict=fake_predict))
    logged = []
    res = run_demo(tmp_path / "demo", videos=1, frames=1, protocols=("exact",),
                   methods=(("nocs-oracle", "nocs-oracle", {}),), reponet="fake-checkpoint",
                   progress=False, log=logged.append)
    reps = {p.stem: json.loads(p.read_text()) for p in res.scores["exact"]}
    rp, oracle = reps["RePoNet-exact"], reps["nocs-oracle-exact"]
    assert rp["categories"] == ["mug"] and rp["metrics"]["mean"]["iou25"] == 100.0
    assert len(oracle["categories"]) == 5
    assert any("RePoNet is scored on the 1 category with a model only (mug)" in x
               for x in logged)
    assert any("subset of the categories: mug" in n for n in rp["notes"])


def test_the_variable_is_not_used_for_results_pickles(tmp_path, monkeypatch, capsys):
    """Results pickles carry their own GT: $POSEBENCH_REAL275 is not read (and not noted)."""
    from test_formats_nocs_pkl import dump, make_result

    d = tmp_path / "pkls"
    dump(d / "results_test_scene_1_0000.pkl", make_result(1)[0])
    monkeypatch.setenv("POSEBENCH_REAL275", str(tmp_path / "not-there"))
    rc, out, err = _run(["score", str(d), "--dataset", "real275", "--quiet", "--jobs", "1"],
                        capsys)
    assert rc == 0, err
    notes = json.loads(out)["notes"]
    assert not any("POSEBENCH_REAL275" in n or "--data-root" in n for n in notes), notes


def _posebench(*args, env_var=None, value=None, cwd=None):
    """``python -m posebench ARGS`` with the variable ``env_var`` set to ``value`` (and every
    other data-root variable unset)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ENV_VARS.values()}
    if env_var is not None:
        env[env_var] = str(value)
    return subprocess.run([sys.executable, "-m", "posebench", *map(str, args)], env=env,
                          cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("cmd", ["score", "validate", "baseline"])
def test_a_root_from_the_variable_that_is_not_a_folder_names_the_variable(cmd, tmp_path):
    (tmp_path / "preds").mkdir()
    argv = {"score": ["score", "preds", "--dataset", "synth", "--quiet"],
            "validate": ["validate", "preds", "--dataset", "synth"],
            "baseline": ["baseline", "pca-box", "--dataset", "synth", "--out", "out"]}[cmd]
    r = _posebench(*argv, env_var="POSEBENCH_SYNTH", value="nowhere", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.splitlines() == [
        "posebench: error: nowhere: $POSEBENCH_SYNTH (the --data-root of synth) is not a folder"]
    assert not (tmp_path / "out").exists()
    # the flag still wins over a stale variable, and a file in the variable is no folder either
    (tmp_path / "afile").write_text("x")
    r = _posebench(*argv, env_var="POSEBENCH_SYNTH", value=tmp_path / "afile", cwd=tmp_path)
    assert r.stderr.splitlines() == [f"posebench: error: {tmp_path / 'afile'}: $POSEBENCH_SYNTH "
                                     "(the --data-root of synth) is not a folder"]


@pytest.mark.parametrize("cmd", ["score", "validate", "baseline"])
def test_a_root_from_the_variable_one_level_off_gets_a_hint_for_the_variable(cmd, root, preds,
                                                                              tmp_path):
    argv = {"score": ["score", preds, "--dataset", "wild6d", "--quiet"],
            "validate": ["validate", preds, "--dataset", "wild6d"],
            "baseline": ["baseline", "pca-box", "--dataset", "wild6d", "--out",
                         tmp_path / "out"]}[cmd]
    r = _posebench(*argv, env_var="POSEBENCH_WILD6D", value=root.parent)
    assert r.returncode == 2
    assert r.stderr.splitlines() == [
        f"posebench: error: {root.parent}: no test_list_<cat>.txt in this folder, "
        "$POSEBENCH_WILD6D (the --data-root of wild6d): not a wild6d root; did you mean "
        f"POSEBENCH_WILD6D={root}?"]
    if cmd != "baseline":   # a root given with the flag: the hint for the flag
        r = _posebench(*argv, "--data-root", root.parent, env_var="POSEBENCH_WILD6D", value=root)
        assert r.stderr.splitlines()[-1] == (
            f"posebench: error: {root.parent}: no test_list_<cat>.txt in this folder: not a "
            f"wild6d root; did you mean --data-root {root}?")


def test_baseline_takes_the_root_from_the_variable(root, tmp_path):
    r = _posebench("baseline", "pca-box", "--dataset", "wild6d", "--out", tmp_path / "out",
                   "--limit", "2", "--quiet", env_var="POSEBENCH_WILD6D", value=root)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == f"note: --data-root not given: using $POSEBENCH_WILD6D = {root}"
    assert (tmp_path / "out" / "predictions.csv").is_file()
