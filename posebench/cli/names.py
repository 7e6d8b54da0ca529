"""The lists of names the command line shows, read from their registries when shown.

Help texts name their lists as ``%(datasets)s``, ``%(protocols)s`` and so on (argparse's own
``%``-placeholders); :class:`HelpFormatter` fills them from the registries when the help is
printed, and :class:`Choices` is a ``choices=`` that reads its registry when a value is
checked. Building the parser therefore reads no registry (the help of one command imports what
that help shows), and no list is typed a second time.

=================  =====================================================================
placeholder        registry
=================  =====================================================================
``datasets``       :data:`posebench.datasets.DATASETS`
``protocols``      :data:`posebench.protocols.PROTOCOLS`
``input_formats``  :data:`posebench.datasets.FORMATS` (``--format`` of score / validate)
``methods``        :func:`posebench.runner.method_names` (the ``posebench.methods`` entry points)
``frame_datasets`` :func:`posebench.datasets.frames.frame_datasets` (methods run on their frames)
``layouts``        ``paper`` and :data:`posebench.tables.LAYOUTS`
``table_formats``  :data:`posebench.tables.FORMATS`
``published``      :func:`posebench.published.available` (``results/published/*.csv``)
``site_published`` :data:`posebench.site.model.DEFAULT_PUBLISHED`
``flavours``       ``auto`` and :data:`posebench.formats.nocs_pkl_write.FLAVOURS`
``conventions``    :data:`posebench.formats.nocs_pkl_convert.CONVENTIONS`
``synth_presets``  :data:`posebench.synth.scenes.PRESETS`
``synth_nocs_layouts`` :data:`posebench.synth.nocs_layout.NOCS_LAYOUTS` (besides ``wild6d``)
``compatible``     :func:`posebench.datasets.roots.compatible_groups` as a sentence
``data_root_env``  :func:`posebench.datasets.roots.env_help` (the ``--data-root`` variables)
``reponet_layouts`` ``auto`` and :data:`reponet.data.LAYOUTS` (``reponet train`` / ``bn-adapt``)
``demo_protocols`` :data:`posebench.cli._demo_impl.DEMO_PROTOCOLS`
=================  =====================================================================
"""
from __future__ import annotations

import argparse
import importlib


def _attr(module: str, name: str):
    return getattr(importlib.import_module(module), name)


def _published() -> list[str]:
    try:
        return list(_attr("posebench.published", "available")())
    except Exception:  # noqa: BLE001 - a help text must print even without the tables
        return []


#: placeholder -> a function returning the names, in the registry's order.
REGISTRIES: dict = {
    "datasets": lambda: list(_attr("posebench.datasets", "DATASETS")),
    "protocols": lambda: list(_attr("posebench.protocols", "PROTOCOLS")),
    "input_formats": lambda: list(_attr("posebench.datasets", "FORMATS")),
    "methods": lambda: list(_attr("posebench.runner", "method_names")()),
    "frame_datasets": lambda: _attr("posebench.datasets.frames", "frame_datasets")(),
    "layouts": lambda: ["paper", *_attr("posebench.tables", "LAYOUTS")],
    "table_formats": lambda: list(_attr("posebench.tables", "FORMATS")),
    "published": _published,
    "site_published": lambda: list(_attr("posebench.site.model", "DEFAULT_PUBLISHED")),
    "flavours": lambda: ["auto", *_attr("posebench.formats.nocs_pkl_write", "FLAVOURS")],
    "conventions": lambda: list(_attr("posebench.formats.nocs_pkl_convert", "CONVENTIONS")),
    "synth_presets": lambda: list(_attr("posebench.synth.scenes", "PRESETS")),
    "synth_nocs_layouts": lambda: list(_attr("posebench.synth.nocs_layout", "NOCS_LAYOUTS")),
    "compatible": lambda: ["; ".join(" and ".join(g) + " are compatible" for g in
                                     _attr("posebench.datasets.roots", "compatible_groups")())],
    "data_root_env": lambda: [_attr("posebench.datasets.roots", "env_help")()],
    "reponet_layouts": lambda: ["auto", *_attr("reponet.data", "LAYOUTS")],
    "demo_protocols": lambda: list(_attr("posebench.cli._demo_impl", "DEMO_PROTOCOLS")),
}


def names(kind: str) -> list[str]:
    """The names of registry ``kind`` (a key of :data:`REGISTRIES`)."""
    return REGISTRIES[kind]()


def listing(kind: str, conj: str = "") -> str:
    """``"a, b, c"`` (or ``"a, b or c"`` with ``conj="or"``) of :func:`names`."""
    got = names(kind)
    if conj and len(got) > 1:
        return ", ".join(got[:-1]) + f" {conj} " + got[-1]
    return ", ".join(got)


class _Params(dict):
    """argparse's help parameters plus every registry listing, computed when named."""

    def __missing__(self, key):
        for conj in ("or", "and"):
            if key.endswith("_" + conj) and key[:-len(conj) - 1] in REGISTRIES:
                return listing(key[:-len(conj) - 1], conj)
        if key in REGISTRIES:
            return listing(key)
        raise KeyError(key)


class HelpFormatter(argparse.HelpFormatter):
    """Fills ``%(datasets)s``, ``%(datasets_or)s`` (``a, b or c``), ``%(datasets_and)s`` and the other
    :data:`REGISTRIES` placeholders in option help and in descriptions."""

    def _expand_help(self, action):
        params = _Params(vars(action), prog=self._prog)
        for name in list(params):
            if params[name] is argparse.SUPPRESS:
                del params[name]
        for name in list(params):
            if hasattr(params[name], "__name__"):
                params[name] = params[name].__name__
        if params.get("choices") is not None:
            params["choices"] = ", ".join(str(c) for c in params["choices"])
        return self._get_help_string(action) % params

    def _format_text(self, text):
        if "%(" in text:
            text = text % _Params(prog=self._prog)
        return super()._format_text(text)


class Choices:
    """A ``choices=`` read from registry ``kind`` when argparse checks a value or lists the
    choices (``extra`` are accepted besides the registry's names, listed first)."""

    def __init__(self, kind: str, extra: tuple = ()):
        self.kind, self.extra = kind, tuple(extra)

    def _all(self) -> list[str]:
        return [*self.extra, *names(self.kind)]

    def __contains__(self, value) -> bool:
        return value in self._all()

    def __iter__(self):
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())

    def __repr__(self) -> str:
        return f"Choices({self.kind!r})"
