"""The registry of published methods (baselines/methods.json) agrees with the published tables and
with the table docs/baselines.md prints of it."""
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


def _docs_table() -> list[list[str]]:
    """The rows of the registry table in docs/baselines.md, section 2 (cells stripped)."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "baselines.md").read_text()
    section = text.split("## 2. The registry of published methods", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| ")]
    assert rows[0].startswith("| method | venue |"), rows[0]
    return [[c.strip() for c in ln.strip("|").replace("\\|", "\x00").split("|")]
            for ln in rows[1:] if not set(ln) <= set("|-: ")]


def _protocol_cell_problems(m, dataset: str, cell: str) -> list[str]:
    pubs = [p for p in m.published if p.dataset == dataset]
    if not pubs:
        return [] if cell in ("—", "-") else [f"{m.name} {dataset}: {cell!r}, registry: none"]
    p = pubs[0]
    bad = []
    if not cell.startswith(f"`{p.protocol}`"):
        bad.append(f"{m.name} {dataset}: {cell!r}, registry: {p.protocol}")
    if p.protocol_basis != "unknown" and f"({p.protocol_basis}" not in cell:
        bad.append(f"{m.name} {dataset}: {cell!r} lacks the basis {p.protocol_basis}")
    return bad


def docs_table_problems(registry, rows) -> list[str]:
    """What the docs table says that the registry does not (method order, venue and year,
    whether posebench convert reads it, the protocol and basis per dataset)."""
    bad = []
    if [r[0] for r in rows] != [m.name for m in registry]:
        bad.append(f"methods {[r[0] for r in rows]} != registry {[m.name for m in registry]}")
    for m, r in zip(registry, rows):
        if r[1] != f"{m.venue} {m.year}":
            bad.append(f"{m.name}: venue {r[1]!r}, registry: {m.venue} {m.year}")
        if r[3] != ("yes" if m.convertible else "no"):
            bad.append(f"{m.name}: convert {r[3]!r}, registry: {m.convertible}")
        bad += _protocol_cell_problems(m, "real275", r[4])
        bad += _protocol_cell_problems(m, "wild6d", r[5])
    return bad


def test_the_docs_table_prints_the_registry():
    assert docs_table_problems(load_registry(), _docs_table()) == []


def test_the_docs_table_check_can_fail():
    rows = _docs_table()
    rows[0][1] = "ICCV 2019"                       # NOCS's venue
    rows[1][3] = "yes"                             # CASS's output is not convertible
    rows[2][5] = "`nocs` (inferred)"               # Shape-Prior on Wild6D: nocs-fixed
    rows[3][4] = "`nocs`"                          # FS-Net REAL275: the basis is missing
    assert docs_table_problems(load_registry(), rows) == [
        "NOCS: venue 'ICCV 2019', registry: CVPR 2019",
        "CASS: convert 'yes', registry: False",
        "Shape-Prior wild6d: '`nocs` (inferred)', registry: nocs-fixed",
        "FS-Net real275: '`nocs`' lacks the basis inferred",
    ]
    assert docs_table_problems(load_registry(), rows[::-1])[0].startswith("methods ")
