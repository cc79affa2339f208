"""d2d_deploy: PyTorch CNN -> int8 C for the GreenWaves GAP8, verified bit-exactly.

Stages (each reads only the artifact of the one before): quantize -> plan -> codegen ->
verify -> report, run in order by d2d_deploy/driver.py. The task that trains the networks is
d2d_drone, plugged in through d2d_deploy/plugins.py. See README.md and docs/DESIGN.md.
"""
__version__ = "0.1.0"


def quantize(*args, **kwargs):
    """d2d_deploy.quant.quantize (imported on first use, so importing d2d_deploy stays cheap)."""
    from d2d_deploy.quant import quantize as _quantize

    return _quantize(*args, **kwargs)
