"""Fuzz the whole path with random PyTorch networks built from the supported layers.

Each network comes from one integer seed (so any failure reproduces with `--seed S --count 1`):
random input (1-8 channels, odd and non-square H x W), a chain of blocks (Conv2d with kernel
1-7 per side, stride 1/2 per side, any legal padding, bias or not; depthwise and pointwise
convs; BatchNorm2d with random statistics; ReLU / ReLU6 / none; MaxPool2d and AvgPool2d, some
followed by an activation; residual blocks conv-BN(-ReLU)-conv-BN + skip (+ ReLU)), then a
head: a 1x1 conv, a Flatten + Linear (+ ReLU + Linear), or a global average pool + Linear.
Each goes through: quantize (random calibration) -> integer ONNX, read back, onnxruntime vs
the simulator -> plan (a quarter with a forced L1 budget between the network's minimum and
1.5 times it, so many tiles) -> codegen -> host C (gcc
ASan+UBSan) vs the simulator on every layer; one in eight also on RV32 under QEMU. Frames:
all-zero, all-255, a checkerboard and uniform random ones.

Classification per network: exact (every rung bit-exact), clean_error (a typed d2d_deploy
error, e.g. L1 too small, with its one-line message), mismatch (a rung differs from the
simulator), crash (any other exception, a failing build or run of the generated C, or an
int32 overflow in the simulator: each is a bug). One JSON line per network goes to --out.

    .venv/bin/python bench/fuzz.py --count 500 --out bench/out/fuzz.jsonl     # the long run
    .venv/bin/python bench/fuzz.py --seed 123 --count 1 -v                    # reproduce one
"""
from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
import traceback
from pathlib import Path

import torch
from torch import nn

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from test_codegen_support import build_shared, frames  # noqa: E402  (the tests' donor-runtime build)

from d2d_deploy import quantize  # noqa: E402
from d2d_deploy.codegen import build as cbuild  # noqa: E402
from d2d_deploy.codegen.emit import generate  # noqa: E402
from d2d_deploy.codegen.project import write_project  # noqa: E402
from d2d_deploy.errors import BudgetError, BuildError, D2DError, VerificationError  # noqa: E402
from d2d_deploy.onnx_io import read_onnx  # noqa: E402
from d2d_deploy.planner.plan import plan_network  # noqa: E402
from d2d_deploy.sim import Int32OverflowError  # noqa: E402
from d2d_deploy.targets import load_target  # noqa: E402
from d2d_deploy.verify import get_backend, run_verification, verify_backend  # noqa: E402

CLASSES = ("exact", "clean_error", "mismatch", "crash")
N_FRAMES = 4


def _act(rng: random.Random) -> nn.Module | None:
    return rng.choice([nn.ReLU(), nn.ReLU(), nn.ReLU6(), None])


class Residual(nn.Module):
    def __init__(self, c: int, k: int, rng: random.Random):
        super().__init__()
        self.body = nn.Sequential(nn.Conv2d(c, c, k, 1, k // 2, bias=rng.random() < 0.5), nn.BatchNorm2d(c), nn.ReLU(),
                                  nn.Conv2d(c, c, k, 1, k // 2, bias=False), nn.BatchNorm2d(c))
        self.post = nn.ReLU() if rng.random() < 0.7 else nn.Identity()

    def forward(self, x):
        return self.post(x + self.body(x))


class FuzzNet(nn.Module):
    def __init__(self, features: list[nn.Module], head: list[nn.Module]):
        super().__init__()
        self.features = nn.Sequential(*features)
        self.head = nn.Sequential(*head)

    def forward(self, x):
        return self.head(self.features(x))


def _out(n: int, k: int, s: int, p0: int, p1: int) -> int:
    return (n + p0 + p1 - k) // s + 1


def _window(rng: random.Random, h: int, w: int, kmax: int):
    """(kernel, stride, (pt, pl, pb, pr)) per side, or None if the tensor is too small."""
    kh, kw = rng.randint(1, min(kmax, h)), rng.randint(1, min(kmax, w))
    if rng.random() < 0.6:
        kw = kh if kh <= w else kw
    sh, sw = rng.choice([1, 1, 2]), rng.choice([1, 1, 2])
    if rng.random() < 0.7:
        sw = sh
    pad = [rng.randint(0, kh // 2), rng.randint(0, kw // 2)]
    ho, wo = _out(h, kh, sh, pad[0], pad[0]), _out(w, kw, sw, pad[1], pad[1])
    if ho < 1 or wo < 1:
        return None
    return (kh, kw), (sh, sw), tuple(pad)


def build_network(seed: int) -> tuple[nn.Module, tuple[int, int, int], dict]:
    """The random network of `seed`, its (C, H, W) input and a short description."""
    rng = random.Random(seed)
    c, h, w = rng.randint(1, 8), rng.randint(6, 48), rng.randint(6, 48)
    shape = (c, h, w)
    torch.manual_seed(seed)
    feats: list[nn.Module] = []
    desc: list[str] = []
    for _ in range(rng.randint(1, 6)):
        kind = rng.choice(["conv", "conv", "conv", "dw", "pw", "maxpool", "avgpool", "res"])
        if kind in ("maxpool", "avgpool"):
            win = _window(rng, h, w, 3)
            if win is None or max(win[0]) < 2:
                continue
            k, s, p = win
            pool = nn.MaxPool2d(k, s, p) if kind == "maxpool" else nn.AvgPool2d(k, s, p)
            feats.append(pool)
            act = _act(rng) if rng.random() < 0.4 else None
            if act is not None:
                feats.append(act)
            h, w = _out(h, k[0], s[0], p[0], p[0]), _out(w, k[1], s[1], p[1], p[1])
            desc.append(f"{kind}{k}s{s}p{p}{'+' + type(act).__name__ if act else ''}")
            continue
        if kind == "res":
            k = rng.choice([1, 3, 3, 5])
            if k > min(h, w):
                continue
            feats.append(Residual(c, k, rng))
            desc.append(f"res{k}")
            continue
        win = _window(rng, h, w, 1 if kind == "pw" else 7)
        if win is None:
            continue
        k, s, p = win
        cout = c if kind == "dw" else rng.randint(1, 24)
        feats.append(nn.Conv2d(c, cout, k, s, p, groups=c if kind == "dw" else 1, bias=rng.random() < 0.5))
        bn = rng.random() < 0.7
        if bn:
            feats.append(nn.BatchNorm2d(cout))
        act = _act(rng)
        if act is not None:
            feats.append(act)
        h, w, c = _out(h, k[0], s[0], p[0], p[0]), _out(w, k[1], s[1], p[1], p[1]), cout
        desc.append(f"{kind}{k}s{s}p{p}c{cout}{'+bn' if bn else ''}{'+' + type(act).__name__ if act else ''}")
    head_kind = rng.choice(["conv", "linear", "gap"]) if h * w * c <= 4096 else rng.choice(["conv", "gap"])
    if head_kind == "conv":
        head = [nn.Conv2d(c, rng.randint(1, 8), 1)]
    elif head_kind == "linear":
        hidden = rng.randint(2, 32)
        head = [nn.Flatten(), nn.Linear(h * w * c, hidden)]
        head += [nn.ReLU(), nn.Linear(hidden, rng.randint(1, 10))] if rng.random() < 0.5 else []
    else:
        head = [nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(c, rng.randint(1, 10))]
    model = FuzzNet(feats, head)
    gen = torch.Generator().manual_seed(seed + 1)
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            n = m.num_features
            m.running_mean.copy_(0.3 * torch.randn(n, generator=gen))
            m.running_var.copy_(0.2 + torch.rand(n, generator=gen))
            m.weight.data.copy_(0.5 + torch.rand(n, generator=gen))
            m.bias.data.copy_(0.2 * torch.randn(n, generator=gen))
    return model.eval(), shape, {"input": list(shape), "blocks": desc, "head": head_kind}


def run_one(seed: int, work: Path, rv32_every: int = 8, verbose: bool = False) -> dict:
    """Every rung for the network of `seed`: {"seed", "class", "stage", "message", ...}."""
    rng = random.Random(seed * 7919 + 1)
    small_l1 = rng.random() < 0.25  # then an L1 budget between the network's minimum and 1.5x it
    backends = ["host"] + (["rv32"] if seed % rv32_every == 0 else [])
    result = {"seed": seed, "l1": None, "backends": backends}
    stage = "build_network"
    t0 = time.time()
    try:
        model, shape, desc = build_network(seed)
        result["net"] = desc
        stage = "quantize"
        graph = quantize(model, calib="random", input_shape=shape, calib_frames=4, seed=seed, progress=False)
        stage = "onnx"
        onnx_path = work / f"fuzz{seed}.q.onnx"
        graph.to_onnx(onnx_path)
        graph = read_onnx(onnx_path)
        images = frames(graph, N_FRAMES, seed=seed)
        rep = run_verification(graph, images, get_backend("onnx"), {"onnx_path": str(onnx_path)}, progress=False)
        if not rep.ok:
            raise VerificationError(f"onnx: {rep.mismatch_line()}")
        stage = "plan"
        overrides = {}
        if small_l1:
            try:
                plan_network(graph, load_target("gap8", {"l1": 64}))
            except BudgetError as exc:
                if hasattr(exc, "l1_needed"):
                    overrides["l1"] = result["l1"] = int(exc.l1_needed * rng.uniform(1.0, 1.5))
        plan = plan_network(graph, load_target("gap8", overrides))
        result["tiles"] = sum(len(lp.tiles) for lp in plan.layers)
        stage = "codegen"
        project = work / f"p{seed % 4}"
        write_project(project, generate(graph, plan, model_name=onnx_path.name))
        for backend in backends:
            stage = backend
            build_shared(project, backend)
            run = cbuild.run(project, backend, graph, images)
            rep = verify_backend(graph, images, run.outputs)
            if not rep.ok:
                raise VerificationError(f"{backend}: {rep.mismatch_line()}")
        result["class"] = "exact"
    except VerificationError as exc:
        result.update({"class": "mismatch", "message": str(exc)})
    except (BuildError, Int32OverflowError) as exc:  # the generated C or the proof failed: a bug
        result.update({"class": "crash", "message": f"{type(exc).__name__}: {exc}"})
    except D2DError as exc:
        result.update({"class": "clean_error", "message": str(exc)})
    except Exception as exc:  # noqa: BLE001 -- anything untyped is a crash, with its traceback
        result.update({"class": "crash", "message": f"{type(exc).__name__}: {exc}",
                       "traceback": traceback.format_exc(limit=8)})
    result["stage"] = stage if result["class"] != "exact" else "done"
    result["seconds"] = round(time.time() - t0, 2)
    if verbose:
        print(json.dumps(result, indent=1))
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--count", type=int, default=20, help="networks (seeds seed .. seed+count-1)")
    ap.add_argument("--rv32-every", type=int, default=8, help="every N-th seed also runs on RV32")
    ap.add_argument("--out", help="append one JSON line per network here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    counts = dict.fromkeys(CLASSES, 0)
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix="d2d_fuzz_") as tmp:
        for seed in range(args.seed, args.seed + args.count):
            r = run_one(seed, Path(tmp), args.rv32_every, args.verbose)
            counts[r["class"]] += 1
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(r) + "\n")
            if r["class"] in ("mismatch", "crash"):
                print(f"seed {seed}: {r['class'].upper()} at {r['stage']}: {r['message']}", flush=True)
            elif not args.verbose:
                print(f"seed {seed}: {r['class']} ({r['stage']}, {r['seconds']} s)", flush=True)
    total = sum(counts.values())
    print(f"{total} networks in {time.time() - t0:.0f} s: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0 if counts["mismatch"] == counts["crash"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
