"""The verification ladder: a backend and the numpy simulator on the same frames, every layer exact.

ladder.py holds the comparison, the backend registry, the onnxruntime backend and the frame
loader; c_backends.py the host and rv32 backends (the generated C project, built and run).
The names below are the package's API (`from d2d_deploy.verify import ...`).
"""
from d2d_deploy.errors import VerificationError
from d2d_deploy.verify.ladder import (BACKENDS, Backend, LayerResult, Mismatch, VerifyReport, available_backends,
                                      center_crop, compare, get_backend, load_frames, register_backend,
                                      run_onnxruntime, run_verification, verify_backend)

__all__ = ["BACKENDS", "Backend", "LayerResult", "Mismatch", "VerificationError", "VerifyReport", "available_backends",
           "center_crop", "compare", "get_backend", "load_frames", "register_backend", "run_onnxruntime",
           "run_verification", "verify_backend"]
