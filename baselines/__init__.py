"""baselines: methods and adapters that emit standard prediction files (``docs/baselines.md``).

- :mod:`baselines.adapters.nocs_pkl`: NOCS-lineage results pickles <-> standard CSV
  (``posebench convert``);
- :mod:`baselines.registry`: the published methods (``methods.json``): output formats,
  conventions, protocols of their published numbers;
- :mod:`baselines.run`: the weight-free baselines ``pca-box`` (:mod:`baselines.pca_box`),
  ``prior-icp`` (:mod:`baselines.prior_icp`) and ``nocs-oracle`` (:mod:`baselines.nocs_oracle`)
  on Wild6D-layout frames (:mod:`baselines.observation`) (``posebench baseline``).

Nothing is imported here.
"""
