"""Benchmark of the PointNet baseline: inference throughput and training time, each against plain PyTorch in the same run.

For each configuration (``small``, ``paper``) it measures

- inference: voxels per second of ``estimator.predict(batch)`` on a TaskBatch of 1024 voxels
  of 100 points (CPU), end to end (numpy in, float64 out);
- training: seconds per epoch per 10k tasks of ``estimator.fit`` (batch 256, Adam, compact
  L1 loss, data read from an HDF5 dataset once, a 64-task validation pass per epoch), by
  default, with BatchNorm, and with bfloat16 mixed precision;

and, in the same run on the same data, a plain PyTorch baseline: the straightforward
PointNet module (Conv1d(k=1) + BatchNorm + ReLU per point, max-pool, MLP head, 5 tanh, two
passes that each encode both scans), called under ``torch.no_grad()`` without ``eval()``
(train-mode semantics) with torch's default threads, and trained by the textbook loop.
Timings are the best of several repetitions, interleaved, so that other load on the
machine hurts both sides alike; the ratio is the figure to compare across machines.

    python benchmarks/bench_estimators.py                 # both configurations
    python benchmarks/bench_estimators.py --quick         # fewer repetitions, smaller training sets
    python benchmarks/bench_estimators.py --out bench.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from voxbench.estimators import TaskBatch, baseline_module, load, synthetic_tasks
from voxbench.training import compact_l1_loss

N_POINTS = 100
BATCH = 1024
TRAIN_BATCH = 256


class PlainPointNet(nn.Module):
    """The straightforward module: Conv1d + BatchNorm + ReLU per point, max-pool, head, 5 tanh, 2 passes."""

    def __init__(self, point_layers, head_layers, output_scale_m=5.0):
        super().__init__()
        layers, c = [], 3
        for w in point_layers:
            layers += [nn.Conv1d(c, w, 1), nn.BatchNorm1d(w), nn.ReLU()]
            c = w
        self.encoder = nn.Sequential(*layers)
        head, c = [], 2 * c
        for w in head_layers:
            head += [nn.Linear(c, w), nn.ReLU()]
            c = w
        head.append(nn.Linear(c, 3))
        self.head = nn.Sequential(*head)
        self.scale = output_scale_m

    def once(self, ref, new):
        f_ref = self.encoder(ref.transpose(1, 2)).max(dim=2)[0]
        f_new = self.encoder(new.transpose(1, 2)).max(dim=2)[0]
        return self.scale * torch.tanh(self.head(torch.cat([f_ref, f_new], dim=1)))

    def forward(self, ref, new):
        t1 = self.once(ref, new)
        return t1 + self.once(ref, new + t1[:, None, :])


def _best(fns: dict, reps: int) -> dict:
    """Best wall time of each callable over ``reps`` interleaved rounds (after one warm-up call each)."""
    for f in fns.values():
        f()
    best = {k: float("inf") for k in fns}
    for _ in range(reps):
        for k, f in fns.items():
            t = time.perf_counter()
            f()
            best[k] = min(best[k], time.perf_counter() - t)
    return best


def bench_inference(variant: str, batch: TaskBatch, reps: int) -> dict:
    est = load("baselines/pointnet", variant=variant, weights=None, inference={"device": "cpu"})
    cfg = est.network_config
    plain = PlainPointNet(cfg.point_layers, cfg.head_layers, cfg.output_scale_m)  # train mode, as constructed
    ref, new = torch.from_numpy(batch.points_ref), torch.from_numpy(batch.points_new)
    fns = {"plain": lambda: _no_grad(plain, ref, new), "voxbench": lambda: est.predict(batch)}
    if variant == "paper":
        bf16 = load(
            "baselines/pointnet", variant=variant, weights=None, inference={"device": "cpu", "precision": "bfloat16"}
        )
        fns["voxbench_bf16"] = lambda: bf16.predict(batch)
    t = _best(fns, reps)
    out = {f"{k}_voxels_per_s": len(batch) / v for k, v in t.items()}
    out["ratio"] = t["plain"] / t["voxbench"]
    if "voxbench_bf16" in t:
        out["ratio_bf16"] = t["plain"] / t["voxbench_bf16"]
    return out


def _no_grad(model, ref, new):
    with torch.no_grad():
        return model(ref, new)


def _plain_epoch(model, opt, data, rng):
    model.train()
    n = len(data["t_true"])
    order = torch.from_numpy(rng.permutation(n))
    for s in range(0, n, TRAIN_BATCH):
        idx = order[s : s + TRAIN_BATCH]
        pred = model(data["points_ref"][idx], data["points_new"][idx])
        loss = compact_l1_loss(pred, data["t_true"][idx], data["U"][idx], data["L"][idx])
        opt.zero_grad()
        loss.backward()
        opt.step()


def bench_training(variant: str, n_train: int, epochs: int, workdir: Path) -> dict:
    from voxbench.data import DatasetWriter, open_dataset

    rng = np.random.default_rng(0)
    train = synthetic_tasks(n_train, 1, rng, n_points=N_POINTS, shadowed=True)
    val = synthetic_tasks(64, 1, rng, n_points=N_POINTS, shadowed=True)
    path = workdir / f"bench-{variant}.h5"
    meta = {
        "dataset_id": f"voxbench/bench-{variant}-v1",
        "recipe": "",
        "seed": 0,
        "family": "objects",
        "sensor": "synthetic",
        "grid": "cartesian",
        "points_per_voxel": N_POINTS,
        "bias_threshold_m": 0.05,
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w = DatasetWriter(path, meta, resume=False, compression=None)
        w.write_shard("train", 0, train)  # object tasks: one voxel per task, no frames table
        w.write_shard("val", 0, val)
        w.finalize()
    ds = open_dataset(path)

    results = {}
    runs = (
        ("voxbench", {}, "float32"),
        ("voxbench_bn", {"batch_norm": True}, "float32"),
        ("voxbench_bf16", {}, "bfloat16"),
    )
    for label, overrides, precision in runs:
        est = load("baselines/pointnet", variant=variant, weights=None, **overrides)
        card = est.fit(
            ds["train"],
            seed=0,
            val=ds["val"],
            epochs=epochs,
            batch_size=TRAIN_BATCH,
            patience=0,
            learning_rates=[5e-4],
            precision=precision,
            progress=False,
        )
        results[label] = min(h["seconds"] for h in card["history"])

    pn = baseline_module("baselines/pointnet")
    cfg = pn.NetworkConfig(
        **{"small": {}, "paper": dict(point_layers=(256, 256, 512, 1024), head_layers=(1024, 1024, 512, 512, 256))}[
            variant
        ]
    )
    plain = PlainPointNet(cfg.point_layers, cfg.head_layers, cfg.output_scale_m)
    opt = torch.optim.Adam(plain.parameters(), lr=5e-4)
    data = {
        k: torch.from_numpy(np.asarray(v, dtype=np.float32) if v.dtype == np.float64 else v)
        for k, v in ds["train"].arrays(["points_ref", "points_new", "U", "L", "t_true"]).items()
    }
    prng = np.random.default_rng(0)
    results["plain"] = _best({"plain": lambda: _plain_epoch(plain, opt, data, prng)}, max(1, epochs - 1))["plain"]
    per10k = {f"{k}_s_per_epoch_per_10k": v * 10_000 / n_train for k, v in results.items()}
    per10k["ratio"] = results["plain"] / results["voxbench"]
    per10k["ratio_bn"] = results["plain"] / results["voxbench_bn"]
    per10k["ratio_bf16"] = results["plain"] / results["voxbench_bf16"]
    per10k["train_tasks"] = n_train
    return per10k


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="small,paper")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions and smaller training sets")
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore", message=".*untrained")
    rng = np.random.default_rng(0)
    batch = TaskBatch.from_arrays(synthetic_tasks(BATCH, 1, rng, n_points=N_POINTS, shadowed=True))
    report = {
        "host": platform.node(),
        "cpu_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "results": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for variant in args.variants.split(","):
            small = variant == "small"
            reps = (3 if args.quick else 5) if small else (1 if args.quick else 2)
            inf = bench_inference(variant, batch, reps)
            n_train = (2048 if args.quick else 4096) if small else (256 if args.quick else 1024)
            tr = bench_training(variant, n_train, epochs=3 if small else 2, workdir=Path(tmp))
            report["results"][variant] = {"inference": inf, "training": tr}
            print(
                f"{variant}: inference {inf['voxbench_voxels_per_s']:,.0f} voxels/s vs plain {inf['plain_voxels_per_s']:,.0f} "
                f"({inf['ratio']:.1f}x)"
                + (
                    f", bfloat16 {inf['voxbench_bf16_voxels_per_s']:,.0f} ({inf['ratio_bf16']:.1f}x)"
                    if "ratio_bf16" in inf
                    else ""
                ),
                flush=True,
            )
            print(
                f"{variant}: training {tr['voxbench_s_per_epoch_per_10k']:.2f} s/epoch/10k tasks vs plain "
                f"{tr['plain_s_per_epoch_per_10k']:.2f} ({tr['ratio']:.1f}x); with BatchNorm "
                f"{tr['voxbench_bn_s_per_epoch_per_10k']:.2f} ({tr['ratio_bn']:.1f}x); bfloat16 mixed precision "
                f"{tr['voxbench_bf16_s_per_epoch_per_10k']:.2f} ({tr['ratio_bf16']:.1f}x)",
                flush=True,
            )
    if args.out:
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
