"""baselines: the weight-free methods that emit standard prediction files (``docs/baselines.md``).

- :mod:`baselines.registry`: the published methods (``methods.json``): output formats,
  conventions, protocols of their published numbers (reference data behind
  ``docs/baselines.md``, section 2; no command reads it);
- :mod:`baselines.run`: the runnable baselines ``pca-box`` (:mod:`baselines.pca_box`),
  ``prior-icp`` (:mod:`baselines.prior_icp`) and ``nocs-oracle`` (:mod:`baselines.nocs_oracle`),
  registered as ``posebench.methods`` entry points and run by :mod:`posebench.runner` on frames
  read by :mod:`posebench.datasets.frames` (``posebench baseline``).

The NOCS results-pickle converter is a format: :mod:`posebench.formats.nocs_pkl_convert`.
Nothing is imported here.
"""
