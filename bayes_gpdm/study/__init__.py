"""Studies: the experiment over many clips, seeds and settings, run on Dask and pooled.

``bayes-gpdm study CONFIG`` (:mod:`.run`) reads a TOML configuration (:mod:`.config`), makes
one cell per clip and grid point (:mod:`.cells`: one report each, keyed by a hash of its inputs,
resumable), runs the unfinished cells on a Dask cluster (:mod:`.engine`: a local cluster of
worker processes by default, any running scheduler by address), and pools the switched −
unswitched differences over clips with a random-effects model sampled by the library's MCMC
(:mod:`.pooled`) into ``study.json`` and a page (:mod:`.page`).
"""
