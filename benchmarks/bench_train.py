"""Benchmark: training throughput (samples/s) on CPU, each row in the precision it names.

    python benchmarks/bench_train.py [--repeats 3] [--samples 1536] [--loop-samples 1024]

Table 1, a training step on random in-memory data.  "plain" is the loop anyone would
write first: torch's nn.LocalResponseNorm, fp32, batch 64, Adam, contiguous tensors.
The following rows add, one at a time, what ``lidarodom train`` does: the banded-matmul
LRN, the sliced weight gradient of the 15-column kernels (``lidarodom.models.layers``,
fp32 only), channels-last, bf16 autocast (only on CPUs with AVX-512 BF16 or AMX, not
with ``LIDARODOM_DISABLE_BF16=1``), batch 128.  The ``odonet`` rows are the default
recipe's network: fp32 as ``lidarodom train`` ran it before the sliced weight gradient
and channels-last in fp32 ("before"), and as it runs now ("after").

Table 2, the whole ``lidarodom.training.loop.train`` (store reads, augmentation, the
step, one epoch of the default recipe on a random store, validation excluded) in fp32,
before and after, in the same run.

Every configuration is timed ``--repeats`` times, interleaved, and the best is kept, so
a shared, noisy machine hurts all rows alike; only the ratios in the same run are
meaningful.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from lidarodom.data.store_writer import StoreWriter
from lidarodom.image import ImageSpec
from lidarodom.models import create_model, layers
from lidarodom.training.config import load_config
from lidarodom.training.loop import train
from lidarodom.training.runtime import cpu_supports_bf16

BF16 = torch.bfloat16
# name, model, batch size, LRN implementation, autocast dtype, channels_last, sliced weight gradient
CONFIGS = [
    ("plain (torch LRN, fp32, batch 64)", "paper", 64, "torch", None, False, False),
    ("banded-matmul LRN, fp32, batch 64", "paper", 64, "ours", None, False, False),
    ("+ sliced weight gradient, fp32", "paper", 64, "ours", None, False, True),
    ("+ channels-last, fp32 (`lidarodom train --config paper` without bf16)", "paper", 64, "ours", None, True, True),
    ("banded-matmul LRN, bf16 autocast, batch 64", "paper", 64, "ours", BF16, False, True),
    ("+ batch 128, bf16", "paper", 128, "ours", BF16, False, True),
    ("+ channels-last, bf16, batch 128", "paper", 128, "ours", BF16, True, True),
    ("odonet, fp32, batch 128: before (oneDNN weight gradient, contiguous)", "odonet", 128, "ours", None, False, False),
    ("odonet, fp32: after (sliced weight gradient, channels-last)", "odonet", 128, "ours", None, True, True),
    ("odonet, bf16, channels-last (`lidarodom train` with bf16)", "odonet", 128, "ours", BF16, True, True),
]


@contextlib.contextmanager
def _sliced(enabled: bool):
    before = layers.SLICED_WEIGHT_GRAD
    layers.SLICED_WEIGHT_GRAD = enabled
    try:
        yield
    finally:
        layers.SLICED_WEIGHT_GRAD = before


def _with_torch_lrn(model: nn.Module) -> nn.Module:
    for block in model.features:
        if isinstance(block, nn.Sequential):
            block[2] = nn.LocalResponseNorm(5, alpha=1e-4, beta=0.75, k=2.0)
    return model


def _make(name: str, lrn: str, channels_last: bool, device: torch.device) -> nn.Module:
    torch.manual_seed(0)
    model = create_model(name, **(load_config("default").model.kwargs if name == "odonet" else {}))
    if lrn == "torch":
        model = _with_torch_lrn(model)
    model = model.to(device)
    return model.to(memory_format=torch.channels_last) if channels_last else model


def samples_per_s(model: nn.Module, batch: int, amp, channels_last: bool, steps: int, device) -> float:
    """Training steps on random in-memory data (the store's loading is benchmarked in bench_store.py)."""
    x = torch.rand(batch, 2, 8, 300, device=device)
    x = x.contiguous(memory_format=torch.channels_last) if channels_last else x
    y = torch.randn(batch, 2, device=device)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    model.train()

    def step() -> None:
        with torch.autocast(device.type, dtype=amp, enabled=amp is not None):
            out = model(x)
        loss = F.mse_loss(out.float(), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(2):  # warm-up: oneDNN primitive creation, allocator
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return batch * steps / (time.perf_counter() - t0)


def _random_store(root: Path, n_frames: int) -> Path:
    """One training sequence of random images and labels: throughput only, nothing to learn."""
    rng = np.random.default_rng(0)
    with StoreWriter(root, spec=ImageSpec()) as writer:
        seq = writer.sequence("k0", {"name": "train", "role": "train", "path": str(root), "format": "synthetic"})
        images = rng.random((n_frames, 8, 300), dtype=np.float32)
        seq.append(images, np.arange(n_frames) * 0.1, np.arange(n_frames), np.full(n_frames, "A"))
        labels = np.column_stack([rng.uniform(0, 15, n_frames), rng.uniform(-0.5, 0.5, n_frames)])
        labels[0] = np.nan
        seq.commit(labels, label_source="synthetic")
    return root


def loop_samples_per_s(store: Path, out: Path, before: bool) -> float:
    """Samples/s of one epoch of ``train`` in fp32 (the metrics' own figure: reads, augmentation, steps)."""
    overrides = {"optim.epochs": 1, "run.precision": "fp32", "run.channels_last": "off" if before else "auto"}
    with _sliced(not before):
        train(store, out, load_config("default").with_overrides(**overrides))
    return json.loads((out / "metrics.jsonl").read_text().splitlines()[0])["samples_per_s"]


def _table(rows: dict[str, tuple[str, float]], ref: str, ref_label: str) -> None:
    print(f"| configuration | precision | samples/s | vs {ref_label} |")
    print("|---|---|---:|---:|")
    for name, (precision, rate) in rows.items():
        print(f"| {name} | {precision} | {rate:.0f} | {rate / rows[ref][1]:.2f}x |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--samples", type=int, default=1536, help="samples per timing of a step configuration")
    parser.add_argument("--loop-samples", type=int, default=1024, help="training pairs of the loop's epoch (0 = skip)")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    device = torch.device(args.device)
    configs = CONFIGS
    if device.type == "cuda":  # the trainer's CUDA path: fp16 AMP, channels-last
        configs = [c[:4] + ((torch.float16,) if c[4] else (None,)) + c[5:] for c in CONFIGS]
    elif not cpu_supports_bf16():
        configs = [c for c in CONFIGS if c[4] is None]
    best = {c[0]: 0.0 for c in configs}
    loop = {"before": 0.0, "after": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        store = _random_store(Path(tmp) / "store", int(args.loop_samples / 0.85 / 2) + 2) if args.loop_samples else None
        for r in range(args.repeats):
            for name, model_name, batch, lrn, amp, cl, sliced in configs:
                with _sliced(sliced):
                    model = _make(model_name, lrn, cl, device)
                    steps = max(3, args.samples // batch)
                    best[name] = max(best[name], samples_per_s(model, batch, amp, cl, steps, device))
            if store is not None and device.type == "cpu":
                for key in loop:
                    rate = loop_samples_per_s(store, Path(tmp) / f"run_{key}_{r}", before=key == "before")
                    loop[key] = max(loop[key], rate)
    print(
        f"\nTraining throughput, {platform.processor() or platform.machine()}, {torch.get_num_threads()} threads, "
        f"torch {torch.__version__}, device {device}, bf16 {'on' if cpu_supports_bf16() else 'off'}, "
        f"best of {args.repeats}\n"
    )
    precision = {None: "fp32", BF16: "bf16", torch.float16: "fp16"}
    _table({c[0]: (precision[c[4]], best[c[0]]) for c in configs}, configs[0][0], "plain")
    if store is not None and device.type == "cpu":
        print(f"\n`lidarodom train`, default recipe, fp32, one epoch of ~{args.loop_samples} samples\n")
        _table(
            {
                "before: oneDNN weight gradient, contiguous": ("fp32", loop["before"]),
                "after: sliced weight gradient, channels-last": ("fp32", loop["after"]),
            },
            "before: oneDNN weight gradient, contiguous",
            "before",
        )


if __name__ == "__main__":
    main()
