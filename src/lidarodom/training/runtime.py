"""Where a training run executes: device, precision, memory format and processes.

DDP follows torchrun's environment (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``,
``MASTER_ADDR``, ``MASTER_PORT``): with ``WORLD_SIZE > 1`` each process joins the
group (gloo on CPU, NCCL on CUDA), trains on its shard of every epoch and rank 0
alone writes files.  Multi-node runs use torchrun's usual ``--nnodes``/``--rdzv``
flags; nothing here is node-specific.
"""

from __future__ import annotations

import contextlib
import datetime
import logging
import os
from dataclasses import dataclass
from functools import lru_cache

import torch
import torch.distributed as dist

from lidarodom.training.config import RunConfig

__all__ = ["Runtime", "resolve_runtime", "cpu_supports_bf16", "shutdown_runtime"]

log = logging.getLogger(__name__)


@dataclass
class Runtime:
    """Resolved execution settings of one process."""

    device: torch.device
    amp_dtype: torch.dtype | None  # autocast dtype, None = fp32
    channels_last: bool
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    owns_process_group: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def precision(self) -> str:
        return {None: "fp32", torch.bfloat16: "bf16", torch.float16: "fp16"}[self.amp_dtype]

    def autocast(self):
        """The forward-pass context: autocast to ``amp_dtype`` or nothing."""
        if self.amp_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.amp_dtype)

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()


DISABLE_BF16_ENV = "LIDARODOM_DISABLE_BF16"


def cpu_supports_bf16() -> bool:
    """True on x86 CPUs with native bf16 matrix instructions (AVX-512 BF16 or AMX), where oneDNN is fast.

    ``LIDARODOM_DISABLE_BF16=1`` (any value but empty or ``0``) makes it False: a CPU
    without bf16, for tests and benchmarks of the fp32 path on any machine.
    """
    if os.environ.get(DISABLE_BF16_ENV, "").strip() not in ("", "0"):
        return False
    return _cpu_flags_have_bf16()


@lru_cache(maxsize=1)
def _cpu_flags_have_bf16() -> bool:
    try:
        with open("/proc/cpuinfo") as fh:
            flags = fh.read()
    except OSError:
        return False
    return " avx512_bf16" in flags or " amx_bf16" in flags


def _device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("device 'cuda' requested but torch sees no CUDA device")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def _amp_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    if precision == "auto":
        if device.type == "cuda":
            return torch.float16  # AMP with a GradScaler
        return torch.bfloat16 if cpu_supports_bf16() else None
    if precision == "fp16" and device.type != "cuda":
        raise RuntimeError("fp16 autocast is for CUDA; use bf16 or fp32 on CPU")
    return {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}[precision]


def _join_process_group(device: torch.device) -> tuple[int, int, int, bool]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    if world <= 1:
        return 0, 1, 0, False
    if dist.is_initialized():
        return dist.get_rank(), dist.get_world_size(), local, False
    backend = "nccl" if device.type == "cuda" else "gloo"
    dist.init_process_group(
        backend=backend, init_method="env://", rank=rank, world_size=world, timeout=datetime.timedelta(minutes=10)
    )
    return rank, world, local, True


def resolve_runtime(cfg: RunConfig) -> Runtime:
    """Device, precision, memory format and process group for ``cfg`` (joins DDP when launched by torchrun)."""
    device = _device(cfg.device)
    rank, world, local, owns = _join_process_group(device)
    if device.type == "cuda":
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
        torch.backends.cudnn.benchmark = True
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", world))
    threads = cfg.threads or max(1, (os.cpu_count() or 1) // max(local_world, 1))
    if device.type == "cpu":
        torch.set_num_threads(threads)
    amp = _amp_dtype(cfg.precision, device)
    # channels-last pays on CUDA and on oneDNN CPUs, in bf16 and in fp32 (benchmarks/bench_train.py)
    channels_last = cfg.channels_last in ("on", "auto")
    rt = Runtime(device, amp, channels_last, rank, world, local, owns)
    log.info("runtime: %s, %s, channels_last=%s, rank %d/%d", device, rt.precision, channels_last, rank, world)
    return rt


def shutdown_runtime(rt: Runtime) -> None:
    """Leave the process group if this run created it."""
    if rt.owns_process_group and dist.is_initialized():
        dist.destroy_process_group()
