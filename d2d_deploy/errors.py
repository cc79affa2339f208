"""Typed user errors.

Every error a user can cause (bad file, unsupported layer, over budget, bad flag) is a
subclass of D2DError. Its message is one line that names the culprit (layer, file, field,
bytes). The CLI prints it as ``error: <message>`` and exits with code 2, no traceback.
A verification mismatch is not a user error: it is VerificationError, exit code 1.
"""


class D2DError(Exception):
    """Base of all user-facing errors (exit code 2)."""

    exit_code = 2


class DataError(D2DError):
    """A dataset file is missing, unreadable, or lacks a field of the schema."""


class CheckpointError(D2DError):
    """A checkpoint cannot be loaded or is for another architecture."""


class UnsupportedError(D2DError):
    """A layer, op or attribute outside the supported set (see SUPPORTED_OPS.md)."""


class QuantizationError(D2DError):
    """Integer parameters cannot be derived (e.g. the int32 overflow bound cannot be met)."""


class ModelError(D2DError):
    """An integer model breaks the integer contract: its int32 bound fails (refused when read),
    or the simulator sees an int32 overflow. A bad model, not a verification mismatch."""


class OnnxFormatError(D2DError):
    """An ONNX file is corrupted or is not an integer graph written by d2d_deploy."""


class BudgetError(D2DError):
    """A layer does not fit L1 or the network does not fit L2."""


class BuildError(D2DError):
    """A generated C project failed to build or run (compiler/emulator missing or failing)."""


class DependencyError(D2DError):
    """A package a command needs is not installed, or is older than its floor (d2d_deploy/deps.py)."""


class VerificationError(Exception):
    """Two rungs of the verification ladder disagree (exit code 1)."""

    exit_code = 1
