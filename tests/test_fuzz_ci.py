"""The CI subset of bench/fuzz.py: 16 random supported networks (seeds 0..15, two of them also
on RV32, about a quarter with a forced small L1) through quantize, onnx, plan, codegen and the
host C; none may mismatch or crash, and most must go all the way (so the fuzzer has teeth).
A failure names its seed: `.venv/bin/python bench/fuzz.py --seed S --count 1 -v` reproduces it."""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import fuzz  # noqa: E402

SEEDS = range(16)


def test_fuzz_subset_has_no_mismatch_and_no_crash(tmp_path):
    results = [fuzz.run_one(seed, tmp_path) for seed in SEEDS]
    bad = [r for r in results if r["class"] in ("mismatch", "crash")]
    assert not bad, "\n".join(f"seed {r['seed']}: {r['class']} at {r['stage']}: {r['message']}" for r in bad)
    exact = [r for r in results if r["class"] == "exact"]
    assert len(exact) >= 12, [(r["seed"], r.get("message")) for r in results if r["class"] != "exact"]
    assert any("rv32" in r["backends"] for r in exact) and any(r["l1"] for r in exact)
