"""The trained FCNN shipped with the package: fcnn.pt, and fcnn.provenance.json saying where it
came from (commands, seeds, data sizes, commit, training time, metrics; tools/ship_checkpoint.py
writes both). `d2d-deploy quantize --checkpoint` and `evaluate --checkpoint` take FCNN_CHECKPOINT.
"""
from pathlib import Path

FCNN_CHECKPOINT = Path(__file__).with_name("fcnn.pt")
FCNN_PROVENANCE = Path(__file__).with_name("fcnn.provenance.json")
