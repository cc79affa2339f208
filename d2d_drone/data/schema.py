"""The drone-to-drone dataset: in-memory form (D2DDataset), HDF5 schema, loader and writer.

One HDF5 file, one row per frame, the fields of SCHEMA (extra fields are ignored, so a real
recording converted to this schema loads unchanged). File attributes carry the camera
intrinsics (fx, fy, cx, cy; Camera defaults when absent) and provenance (generator,
generator_version, seed, ...). Every defect of a file is a DataError naming the file and
the field. Writing is atomic: a temporary file in the target directory, then a rename.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from d2d_deploy.atomic import atomic_path
from d2d_drone.data.camera import Camera
from d2d_deploy.errors import DataError

IMAGE_SIZE = 160

# field -> (canonical dtype, shape after the leading frame axis)
SCHEMA: dict[str, tuple[np.dtype, tuple[int, ...]]] = {
    "image": (np.dtype(np.uint8), (IMAGE_SIZE, IMAGE_SIZE)),
    "proj_u": (np.dtype(np.float32), ()),
    "proj_v": (np.dtype(np.float32), ()),
    "distance": (np.dtype(np.float32), ()),
    "pose_rel": (np.dtype(np.float32), (4,)),
    "led_status": (np.dtype(np.uint8), ()),
    "split": (np.dtype(np.uint8), ()),
}
# dtype kinds a file may store for each canonical kind ('b' bool, 'i' signed, 'u' unsigned, 'f' float)
_ACCEPTED_KINDS = {"u": "biu", "f": "f"}
# value ranges of the integer fields (inclusive)
_INT_RANGE = {"image": (0, 255), "led_status": (0, 1), "split": (0, 2)}
SPLIT_NAMES = {0: "train", 1: "val", 2: "test"}


@dataclass
class D2DDataset:
    image: np.ndarray  # uint8 [N,160,160]
    proj_u: np.ndarray  # float32 [N] pixels
    proj_v: np.ndarray  # float32 [N] pixels
    distance: np.ndarray  # float32 [N] metres, Euclidean norm of the target position
    pose_rel: np.ndarray  # float32 [N,4]: x, y, z (m), yaw (rad) of the target in the camera frame
    led_status: np.ndarray  # uint8 [N] 0/1, the LED's state (on/off), visible or not
    split: np.ndarray  # uint8 [N] 0 train, 1 val, 2 test
    attrs: dict = field(default_factory=dict)  # fx, fy, cx, cy, generator, generator_version, seed, ...

    def __len__(self) -> int:
        return int(self.image.shape[0])

    def subset(self, idx) -> "D2DDataset":
        """Rows `idx` (indices, boolean mask or slice) as a new dataset; attrs copied."""
        return D2DDataset(**{name: getattr(self, name)[idx] for name in SCHEMA}, attrs=dict(self.attrs))

    @property
    def camera(self) -> Camera:
        cam = Camera()
        return Camera(**{k: float(self.attrs.get(k, getattr(cam, k))) for k in ("fx", "fy", "cx", "cy")},
                      width=int(self.image.shape[2]), height=int(self.image.shape[1]))


def _check_field(source: str, name: str, dtype: np.dtype, shape: tuple[int, ...]) -> None:
    want, suffix = SCHEMA[name]
    if dtype.kind not in _ACCEPTED_KINDS[want.kind]:
        raise DataError(f"dataset '{source}': field '{name}' has dtype {dtype}, expected {want}")
    if tuple(shape[1:]) != suffix or len(shape) != 1 + len(suffix):
        raise DataError(f"dataset '{source}': field '{name}' has shape {tuple(shape)}, "
                        f"expected (N{''.join(f', {s}' for s in suffix)})")


def _check_lengths(source: str, lengths: dict[str, int]) -> int:
    n = lengths["image"]
    for name, length in lengths.items():
        if length != n:
            raise DataError(f"dataset '{source}': field '{name}' has {length} rows, field 'image' has {n}")
    return n


def _to_canonical(source: str, name: str, values: np.ndarray) -> np.ndarray:
    want = SCHEMA[name][0]
    if name in _INT_RANGE and values.size:
        lo, hi = _INT_RANGE[name]
        bad = np.flatnonzero((values.reshape(len(values), -1) < lo).any(1) | (values.reshape(len(values), -1) > hi).any(1))
        if bad.size:
            raise DataError(f"dataset '{source}': field '{name}' holds values outside {lo}..{hi} (first at row {bad[0]})")
    if values.dtype.kind == "f" and values.size:
        bad = np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(1))
        if bad.size:
            raise DataError(f"dataset '{source}': field '{name}' holds NaN or Inf ({bad.size} row(s), first at row {bad[0]})")
    return np.ascontiguousarray(values, dtype=want)


def _attr_value(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def load_dataset(path, split: int | None = None, max_frames: int | None = None) -> D2DDataset:
    """Read a file of this schema; optionally only one split (0/1/2) and the first `max_frames` rows of it."""
    source = str(path)
    if split is not None and split not in SPLIT_NAMES:
        raise DataError(f"dataset '{source}': split {split} is not one of 0 (train), 1 (val), 2 (test)")
    if not Path(path).is_file():
        raise DataError(f"dataset '{source}': no such file")
    if not h5py.is_hdf5(path):
        raise DataError(f"dataset '{source}': not an HDF5 file")
    try:
        with h5py.File(path, "r") as f:
            for name in SCHEMA:
                if name not in f or not isinstance(f[name], h5py.Dataset):
                    raise DataError(f"dataset '{source}': missing field '{name}'")
                _check_field(source, name, f[name].dtype, f[name].shape)
            n = _check_lengths(source, {name: f[name].shape[0] for name in SCHEMA})
            split_all = _to_canonical(source, "split", f["split"][()])
            rows = np.arange(n) if split is None else np.flatnonzero(split_all == split)
            rows = rows[:max_frames] if max_frames is not None else rows
            # read the contiguous span covering the selected rows, then pick them (h5py point reads are slow)
            start, stop = (int(rows[0]), int(rows[-1]) + 1) if rows.size else (0, 0)
            columns = {name: _to_canonical(source, name, f[name][start:stop][rows - start]) for name in SCHEMA}
            attrs = {key: _attr_value(value) for key, value in f.attrs.items()}
    except OSError as exc:  # truncated or corrupted HDF5
        raise DataError(f"dataset '{source}': unreadable HDF5 ({exc})") from None
    default = Camera()
    for key in ("fx", "fy", "cx", "cy"):
        value = attrs.get(key, getattr(default, key))
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise DataError(f"dataset '{source}': attribute '{key}' is {value!r}, expected a number (pixels)")
        attrs[key] = float(value)
    return D2DDataset(**columns, attrs=attrs)


def validate_dataset(ds: D2DDataset, source: str = "<memory>") -> None:
    """The same checks the loader applies, on an in-memory dataset."""
    for name in SCHEMA:
        values = np.asarray(getattr(ds, name))
        _check_field(source, name, values.dtype, values.shape)
        _to_canonical(source, name, values)
    _check_lengths(source, {name: np.asarray(getattr(ds, name)).shape[0] for name in SCHEMA})


def _h5_attr(value):
    if isinstance(value, (str, int, float, bool, np.generic, np.ndarray)):
        return value
    return json.dumps(value)


def save_dataset(ds: D2DDataset, path) -> None:
    """Write `ds` to `path` (HDF5) atomically: a temporary file next to it, then a rename."""
    target = Path(path)
    validate_dataset(ds, str(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as tmp, h5py.File(tmp, "w") as f:
        for name in SCHEMA:
            f.create_dataset(name, data=np.ascontiguousarray(getattr(ds, name), dtype=SCHEMA[name][0]))
        for key, value in ds.attrs.items():
            if value is not None:
                f.attrs[key] = _h5_attr(value)


def assign_split(n: int, seed: int, val_frac: float = 0.0, test_frac: float = 0.0) -> np.ndarray:
    """uint8 [n] split labels: a seeded shuffle puts round(val_frac*n) rows in val, round(test_frac*n) in test."""
    if val_frac < 0 or test_frac < 0 or val_frac + test_frac > 1:
        raise ValueError(f"split fractions val={val_frac}, test={test_frac} must be >= 0 and sum to <= 1")
    order = np.random.default_rng([seed, 2]).permutation(n)
    n_val, n_test = round(val_frac * n), round(test_frac * n)
    split = np.zeros(n, dtype=np.uint8)
    split[order[:n_val]] = 1
    split[order[n_val:n_val + n_test]] = 2
    return split

