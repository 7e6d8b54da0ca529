"""The registry of published methods (baselines/methods.json) agrees with the published tables."""
from __future__ import annotations

import json
import shlex

import pytest

from baselines.registry import (OUTPUT_FORMATS, RegistryError, get_method, load_registry,
                                method_names)
from posebench.cli import build_parser
from posebench.errors import PosebenchError
from posebench.published import load_published
from posebench.protocols import get_protocol

PAPER_METHODS = ("NOCS", "CASS", "Shape-Prior", "FS-Net", "DualPoseNet", "SGPA", "CPS++",
                 "RePoNet")


def test_the_eight_methods_of_the_paper():
    assert method_names() == PAPER_METHODS
    for m in load_registry():
        assert m.output_format in OUTPUT_FORMATS
        assert m.published, m.name
        assert m.year >= 2019 and m.venue


@pytest.mark.parametrize("table", ["reponet-real275", "reponet-wild6d"])
def test_protocols_agree_with_the_published_tables(table):
    t = load_published(table)
    seen = 0
    for row in t.rows:
        try:
            m = get_method(row.method)
        except PosebenchError:
            continue
        pubs = [p for p in m.published if p.dataset == row.dataset]
        assert len(pubs) == 1, (m.name, row.dataset)
        assert pubs[0].source == table
        assert (pubs[0].protocol, pubs[0].protocol_basis) == (row.protocol, row.protocol_basis), \
            (row.method, row.dataset)
        seen += 1
    assert seen == len(t.rows)  # every published row belongs to a registered method


def test_every_registered_dataset_entry_has_published_rows():
    tables = {n: load_published(n) for n in ("reponet-real275", "reponet-wild6d")}
    for m in load_registry():
        for p in m.published:
            rows = [r for r in tables[p.source].rows
                    if r.dataset == p.dataset and get_method(r.method) is m]
            assert rows, (m.name, p.dataset)


def test_protocol_names_are_posebench_protocols():
    for m in load_registry():
        for p in m.published:
            if p.protocol != "unknown":
                assert get_protocol(p.protocol).name == p.protocol


def test_lookup_by_key_name_variant_case_insensitive():
    assert get_method("reponet-semi").name == "RePoNet"
    assert get_method("SPD").name == "Shape-Prior"
    assert get_method("shape-prior") is get_method("Shape-Prior")
    assert get_method("RePoNet").protocol("wild6d") == "nocs-fixed"
    assert get_method("FS-Net").protocol("wild6d") is None
    with pytest.raises(PosebenchError, match="unknown method"):
        get_method("GPV-Pose")


def test_convert_commands_are_valid_cli_invocations():
    parser = build_parser()
    convertible = [m for m in load_registry() if m.convertible]
    assert {m.name for m in convertible} == {"NOCS", "Shape-Prior", "DualPoseNet", "SGPA",
                                            "RePoNet"}
    for m in convertible:
        args = parser.parse_args(shlex.split(m.output["posebench_convert"])[1:])
        assert args.command == "convert"
        # the dataset of the command is one the method's numbers were published on
        assert args.dataset in {p.dataset for p in m.published}


@pytest.mark.parametrize("mutate,field", [
    (lambda d: d["methods"][0]["published"][0].__setitem__("protocol", "axis0"), "published.protocol"),
    (lambda d: d["methods"][1]["output"].__setitem__("format", "xml"), "output.format"),
    (lambda d: d["methods"][2].pop("venue"), "venue"),
    (lambda d: d["methods"][3].__setitem__("variants", ["NOCS"]), None),
    (lambda d: d["methods"][0]["output"].__setitem__("posebench_convert", None),
     "output.posebench_convert"),
    (lambda d: d.__setitem__("schema", 2), "schema"),
])
def test_malformed_registry_is_refused_with_the_field(tmp_path, mutate, field):
    from baselines.registry import REGISTRY_PATH

    data = json.loads(REGISTRY_PATH.read_text())
    mutate(data)
    p = tmp_path / "methods.json"
    p.write_text(json.dumps(data))
    with pytest.raises(RegistryError) as exc:
        load_registry(p)
    if field is not None:
        assert exc.value.field == field
    assert str(p) in str(exc.value)
