"""Benchmark: training throughput (samples/s) of the paper's network, plain PyTorch vs our trainer.

    python benchmarks/bench_train.py [--repeats 3] [--steps 12]     # prints a markdown table

"plain" is the loop anyone would write first: torch's nn.LocalResponseNorm, fp32,
batch 64, Adam, contiguous tensors.  "ours" is lidarodom.training.loop's step for the same
network (same parameters, same maths): the banded-matmul LRN, bf16 autocast on
CPUs with AVX-512 BF16 and channels-last (fp16 AMP + channels-last on CUDA), batch 128.  The
intermediate rows show what each change contributes.  Every configuration is timed
``--repeats`` times, interleaved, and the best is kept, so a shared, noisy machine
hurts all rows alike; only the ratios to "plain" in the same run are meaningful.
"""

from __future__ import annotations

import argparse
import platform
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

from lidarodom.models import create_model
from lidarodom.training.config import load_config
from lidarodom.training.runtime import cpu_supports_bf16

# name, model, batch size, LRN implementation, autocast dtype, channels_last
CONFIGS = [
    ("plain (torch LRN, fp32, batch 64)", "paper", 64, "torch", None, False),
    ("banded-matmul LRN, fp32, batch 64", "paper", 64, "ours", None, False),
    ("+ bf16 autocast, batch 64", "paper", 64, "ours", torch.bfloat16, False),
    ("+ batch 128", "paper", 128, "ours", torch.bfloat16, False),
    ("ours: + channels-last (lidarodom train)", "paper", 128, "ours", torch.bfloat16, True),
    ("odonet (default recipe), batch 128, channels-last", "odonet", 128, "ours", torch.bfloat16, True),
]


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--samples", type=int, default=1536, help="samples per timing")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    device = torch.device(args.device)
    configs = CONFIGS
    if device.type == "cuda":  # the trainer's CUDA path: fp16 AMP, channels-last
        configs = [c[:4] + ((torch.float16, c[5]) if c[4] else (None, c[5])) for c in CONFIGS]
    elif not cpu_supports_bf16():
        configs = [c for c in CONFIGS if c[4] is None]
    best = {c[0]: 0.0 for c in configs}
    for _ in range(args.repeats):
        for name, model_name, batch, lrn, amp, cl in configs:
            model = _make(model_name, lrn, cl, device)
            steps = max(3, args.samples // batch)
            best[name] = max(best[name], samples_per_s(model, batch, amp, cl, steps, device))
    plain = best[configs[0][0]]
    print(
        f"\nTraining throughput, {platform.processor() or platform.machine()}, {torch.get_num_threads()} threads, "
        f"torch {torch.__version__}, device {device}, best of {args.repeats}\n"
    )
    print("| configuration | samples/s | vs plain |")
    print("|---|---:|---:|")
    for name in best:
        print(f"| {name} | {best[name]:.0f} | {best[name] / plain:.2f}x |")


if __name__ == "__main__":
    main()
