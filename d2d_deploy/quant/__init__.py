"""The quantizer: torch model -> integer graph (IntGraph) per the integer contract (d2d_deploy/ir.py, docs/DESIGN.md).

capture (torch.fx, support checks, BN folding) -> calibrate (activation ranges) -> params
(kappa/lambda/shift with the int32 overflow proof) -> optional QAT on the fake-quant network
-> lower (IntGraph, + the FCNN's integer decode) -> report (quant.json).
"""
from d2d_deploy.quant.api import QuantResult, load_model, quantize, quantize_model

__all__ = ["QuantResult", "load_model", "quantize", "quantize_model"]
