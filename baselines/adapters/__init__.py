"""Adapters between other tools' output files and the standard prediction format.

- :mod:`baselines.adapters.nocs_pkl`: NOCS-lineage per-image results pickles (NOCS, Shape-Prior
  and its forks, DualPoseNet, Wild6D / RePoNet) to the standard CSV, and back (CSV + dataset GT
  to pickles the legacy evaluation scripts accept). CLI: ``posebench convert``.

Nothing is imported here (``import baselines.adapters`` does no work).
"""
