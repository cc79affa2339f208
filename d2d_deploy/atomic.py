"""Atomic file writes: the content goes to a temporary file beside the target, which is renamed
over the target only once complete, so a failed or interrupted run leaves the previous file (or
nothing), never a half-written one. The file gets the mode a plain open() would give.

`atomic_path` hands out the temporary path for libraries that write files themselves (h5py,
torch.save, matplotlib); `write_bytes_atomic`, `write_text_atomic`, `write_json_atomic` write
content directly. Creating the target's directory is up to the caller. `check_writable` is
called by the commands before their work starts, so an unwritable output is one error line
up front, not a traceback after a training run.
"""
from __future__ import annotations

import json
import os
import secrets
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

from d2d_deploy.errors import D2DError

_NAME_ATTEMPTS = 100


def _create_beside(path: Path) -> Path:
    """A new empty file in path's directory, named `.<name>.<random><suffix>` (hidden; the
    suffix kept for libraries that go by the extension). Created with os.open and mode 0o666 so
    the umask applies as for open() (mkstemp would make it 0600)."""
    for _ in range(_NAME_ATTEMPTS):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}{path.suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path}: no free temporary name beside it after {_NAME_ATTEMPTS} attempts")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path` to write; on normal exit rename it over `path`,
    on an exception remove it and re-raise."""
    path = Path(path)
    tmp = _create_beside(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | Path, text: str) -> None:
    """UTF-8, newlines as given."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, obj, *, default: Callable | None = None, allow_nan: bool = True) -> None:
    """obj as indented JSON plus a final newline; `default` and `allow_nan` as in json.dumps."""
    write_text_atomic(path, json.dumps(obj, indent=2, default=default, allow_nan=allow_nan) + "\n")


def check_writable(path: str | Path, flag: str, kind: str = "file") -> None:
    """D2DError (one line naming the flag and the directory) unless `path` can be written:
    kind "file" (written beside itself), "dir" (a directory written into; created if missing)
    or "project" (a directory replaced as a whole from a sibling). Probes by creating and
    removing a hidden file where the write will happen (the nearest existing directory), so
    read-only file systems and permissions count as they will for the real write."""
    path = Path(path)
    if kind == "file" and path.is_dir():
        raise D2DError(f"{flag} '{path}': is a directory, expected a file")
    if kind != "file" and path.exists() and not path.is_dir():
        raise D2DError(f"{flag} '{path}': exists and is not a directory")
    where = path if kind == "dir" else path.parent
    while not where.exists() and where != where.parent:
        where = where.parent
    if not where.is_dir():
        raise D2DError(f"{flag} '{path}': '{where}' is not a directory")
    try:
        _create_beside(where / ".d2d_write_probe").unlink()
    except OSError as exc:
        raise D2DError(f"{flag} '{path}': cannot write in '{where}' ({exc.strerror or type(exc).__name__})") from None
