"""d2d_drone: the nano-drone to nano-drone relative-localization task, built on d2d_deploy.

The FCNN and the Frontnet-style baseline (models/), the synthetic dataset and its HDF5 schema
(data/), training, evaluation with the paper's metrics, plots, the float vs int8 accuracy
table, and the commands info/synth/train/evaluate. It reaches the toolchain only through
d2d_deploy's public modules, and the toolchain reaches it only through the entry points
declared in pyproject.toml (d2d_deploy/plugins.py).
"""
