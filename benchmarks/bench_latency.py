"""Per-scan latency on one CPU core: data image + network, per backend, against KISS-ICP; live sustained rate.

    python benchmarks/bench_latency.py                      # random-weight paper network
    python benchmarks/bench_latency.py --checkpoint RUN/best.pt --store STORE --role test
    python benchmarks/bench_latency.py --live-seconds 10    # also replay 10 s at rate 1.0 into `live`
    python benchmarks/bench_latency.py --realtime 10        # SCHED_FIFO while timing (root / CAP_SYS_NICE)

Pins the process to one core (``os.sched_setaffinity``) and one thread
(``torch.set_num_threads(1)``, one ONNX Runtime thread).  Scans are a simulated
VLP-16 drive (``lidarodom.sim``, preset ``tiny``; synthetic street scans without the
simulator).  The backends take turns in rounds (a block of all scans each), so a
neighbour's load on a shared machine hits all of them alike; only ratios to the
PyTorch reference measured in the same run mean something there.  Prints markdown tables.

Besides the wall time of each scan, the tables give its CPU time (this thread's,
``time.thread_time``) and the share of scans during which the thread was preempted
(an involuntary context switch, ``getrusage(RUSAGE_THREAD)``): wall minus CPU is
time other processes took, so a tail in the wall time with none in the CPU time is
the neighbours', not ours.  The garbage collector is frozen after the warm-up round,
as the live loop should do (:func:`lidarodom.live.realtime.freeze_gc`).  With
``--realtime`` each timed block runs under ``SCHED_FIFO`` (nobody preempts it) and the
scheduler is restored between blocks, so neighbours get the core back; ``--period-ms``
paces the scans like a sensor (sleeping in between; caches go cold as in `live`).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lidarodom.live.realtime import freeze_gc, pin_to_core, realtime_priority

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = ("torch", "onnx", "onnx-int8")
INT8_NORMAL = "onnx-int8/normal"  # with --realtime: the int8 blocks again without it, for the before/after


def pin_to_one_core(core: int | None) -> int:
    import torch

    chosen = pin_to_core(core)
    torch.set_num_threads(1)
    return chosen


@dataclass
class Timings:
    """Per call: wall seconds, this thread's CPU seconds, and whether it was preempted meanwhile."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    preempted: list[bool] = field(default_factory=list)

    def add(self, wall: float, cpu: float, preempted: bool) -> None:
        self.wall.append(wall)
        self.cpu.append(cpu)
        self.preempted.append(preempted)

    def drop_first(self) -> Timings:
        return Timings(self.wall[1:], self.cpu[1:], self.preempted[1:])


def timed(fn: Callable[..., object], *args) -> tuple[object, float, float, bool]:
    """(fn(*args), wall s, thread CPU s, preempted): an involuntary context switch during the call."""
    switches = resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw
    cpu, wall = time.thread_time(), time.perf_counter()
    out = fn(*args)
    wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
    return out, wall, cpu, resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw > switches


class Pacer:
    """Sleeps until the next multiple of ``period_s`` since the block started (0: no pause)."""

    def __init__(self, period_s: float) -> None:
        self.period_s, self._next = period_s, time.perf_counter()

    def wait(self) -> None:
        if self.period_s > 0:
            self._next += self.period_s
            time.sleep(max(0.0, self._next - time.perf_counter()))


def _between_blocks(priority: int | None) -> None:
    """Under --realtime the blocks starve the neighbours on this core: give it back for a moment."""
    if priority is not None:
        time.sleep(0.02)


def load_model(checkpoint: Path | None):
    """(model, spec, target_mean, target_std): a checkpoint's, or the random-weight paper network."""
    import torch

    from lidarodom.image import PAPER_SPEC
    from lidarodom.models import create_model

    if checkpoint is None:
        torch.manual_seed(0)
        return create_model("paper").eval(), PAPER_SPEC, [5.0, 0.0], [6.0, 0.44], "paper (random weights)"
    from lidarodom.models.checkpoint import build_model, load_checkpoint

    ckpt = load_checkpoint(checkpoint)
    return build_model(ckpt), ckpt.image_spec, ckpt.target_mean, ckpt.target_std, f"{ckpt.model_name} ({checkpoint})"


def make_scans(n: int, seed: int = 0) -> tuple[list[np.ndarray], str]:
    """Consecutive VLP-16 scans of a simulated drive (the `tiny` preset), or synthetic street scans."""
    try:
        from lidarodom.sim import Simulation, make_preset

        sim = Simulation(make_preset("tiny", seed=seed))
        scans = [np.ascontiguousarray(sim.render(0, k).points[:, :3]) for k in range(n)]
        return scans, "simulated VLP-16 drive (preset tiny)"
    except ImportError:
        from lidarodom.export import synthetic_scan

        scans = [synthetic_scan(np.random.default_rng(seed), shift_m=1.0 * k) for k in range(n)]
        return scans, "synthetic VLP-16-like street scans"


def _time_each(fn, items: list, rounds: int, priority: int | None) -> Timings:
    """``fn`` on every item, ``rounds`` times, each round a block at ``priority``."""
    out = Timings()
    for _ in range(rounds):
        with realtime_priority(priority):
            for item in items:
                out.add(*timed(fn, item)[1:])
        _between_blocks(priority)
    return out


def measure_witness(scans: list[np.ndarray], spec, rounds: int, *, priority: int | None = None) -> Timings:
    """The quality witness alone on each consecutive pair (part of every backend's latency)."""
    from lidarodom.image import make_image
    from lidarodom.inference.quality import image_flow

    images = [make_image(s, spec=spec) for s in scans]
    pairs = [np.stack([b, a])[None] for a, b in zip(images, images[1:])]
    witness = functools.partial(image_flow, spec=spec)
    witness(pairs[0])  # compiled
    return _time_each(witness, pairs, rounds, priority)


def measure_image(scans: list[np.ndarray], spec, rounds: int, *, priority: int | None = None) -> Timings:
    """The data image alone (the image part of every backend's latency)."""
    from lidarodom.image import make_image

    return _time_each(functools.partial(make_image, spec=spec), scans, rounds, priority)


def measure_latency(
    blocks: dict[str, tuple], scans: list[np.ndarray], rounds: int, *, period_s: float = 0.0
) -> dict[str, Timings]:
    """Latency of update() per block (name -> (predictor, real-time priority or None)): ``Estimate.latency_s``
    (data image + network), CPU time, preemption.

    Each round runs every block over all scans in turn: load from neighbours on a
    shared machine hits all backends alike, while within a block the caches hold what
    a live system running that one backend would hold (interleaving scan by scan let
    PyTorch's 20 MB of fp32 weights evict the int8 ones before every scan).  Round 0
    warms up (allocations, first-call compilation); then the garbage collector is frozen.
    Refinement and registration are turned off in each predictor (bench_register.py times them).
    """
    out = {name: Timings() for name in blocks}
    for p, _ in blocks.values():  # image + network (issue 28's item 5): the stages on raw scans are timed elsewhere
        p.use_refinement(False)
    for r in range(rounds + 1):
        if r == 1:
            freeze_gc()
        order = list(blocks.items())
        for name, (p, priority) in order if r % 2 else order[::-1]:
            p.reset()
            with realtime_priority(priority):
                pacer = Pacer(period_s)
                for k, s in enumerate(scans):
                    pacer.wait()
                    est, _, cpu, preempted = timed(p.update, s, 1000.0 + 0.1 * k)
                    if est is not None and r > 0:
                        out[name].add(est.latency_s, cpu, preempted)
            _between_blocks(priority)
    return out


def measure_kiss_icp(scans: list[np.ndarray], rounds: int, *, priority: int | None = None) -> Timings | None:
    """KISS-ICP's registration per frame on the same VLP-16-like scans (None if not installed)."""
    try:
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP
    except ImportError:
        return None
    out = Timings()
    for _ in range(rounds):
        config = KISSConfig()  # as lidarodom.evaluation.baselines.kiss_icp_motion configures it
        config.data.max_range, config.data.min_range, config.data.deskew = 100.0, 1.0, False
        config.mapping.voxel_size = 1.0  # KISS-ICP's rule: max_range / 100
        config.registration.max_num_threads = 1
        odometry = KissICP(config)
        for s in scans:
            points = np.asarray(s[:, :3], np.float64)
            with realtime_priority(priority):
                out.add(*timed(odometry.register_frame, points, np.zeros(len(points)))[1:])
            _between_blocks(priority)
    return out.drop_first()  # the first frame has no map to register against


def accuracy(model, spec, mean, std, store: Path | None, role: str, n_calibration: int) -> dict:
    """int8 vs fp32 ONNX on held-out pairs, as the Predictor delivers them (SI, speed >= 0):
    the difference, and (with a store) each one's error vs the labels."""
    from lidarodom.export import compare_outputs, store_calibration_pairs, synthetic_pairs
    from lidarodom.inference.predictor import Predictor

    if store is not None:
        from lidarodom.data.dataset import PairDataset

        data = PairDataset(store, roles=[role], spec=spec)
        x, y = data.get_batch(np.arange(len(data)))
        pairs, labels = np.asarray(x, np.float32), np.asarray(y, np.float64)
        calibration = store_calibration_pairs(store, spec, n_calibration)  # all roles: ranges, not labels
        source = f"{len(pairs)} pairs of role {role!r} in {store}"
    else:
        pairs, labels = synthetic_pairs(spec, 64, seed=99), None
        calibration = synthetic_pairs(spec, n_calibration, seed=1)
        source = f"{len(pairs)} synthetic street pairs"
    common = {"spec": spec, "target_mean": mean, "target_std": std}
    fp32_si = Predictor(model, backend="onnx", **common).predict_batch(pairs)
    int8_si = Predictor(model, backend="onnx-int8", calibration_pairs=calibration, **common).predict_batch(pairs)
    report = {
        "source": source,
        "diff": compare_outputs(fp32_si, int8_si, label_scale=np.asarray(std)),
        "spread": (fp32_si.std(axis=0)).tolist(),
    }
    if labels is not None:
        report["rms_fp32"] = np.sqrt(((fp32_si - labels) ** 2).mean(axis=0)).tolist()
        report["rms_int8"] = np.sqrt(((int8_si - labels) ** 2).mean(axis=0)).tolist()
    return report


def live_sustained(seconds: float, onnx_path: Path, priority: int | None = None) -> dict:
    """Replay ``seconds`` of a 10 Hz VLP-16 drive at rate 1.0 into a `lidarodom live` process; its counters.

    With ``priority`` the live process runs under ``chrt -f PRIORITY`` (SCHED_FIFO), as on the vehicle.
    """
    sys.path.insert(0, str(ROOT / "tests" / "live"))
    from vlp16_packets import drive_packets

    from lidarodom.live import replay_datagrams

    datagrams = drive_packets(seconds * 10 + 0.2, speed=10.0)
    with tempfile.TemporaryDirectory(prefix="lidarodom-live-") as tmp:
        tmp = Path(tmp)
        port = 23000 + os.getpid() % 1000
        chrt = [] if priority is None else ["chrt", "-f", str(priority)]
        live = subprocess.Popen(
            [
                *chrt,
                sys.executable,
                "-m",
                "lidarodom",
                "live",
                str(onnx_path),
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--out",
                str(tmp / "est.jsonl"),
                "--summary",
                str(tmp / "summary.json"),
                "--status-every",
                "0",
            ],
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
        )
        while "listening on" not in (line := live.stderr.readline()) and line:
            pass
        stats = replay_datagrams(datagrams, port=port, rate=1.0)
        time.sleep(0.5)
        live.send_signal(signal.SIGINT)
        live.wait(timeout=10)
        live.stderr.close()
        summary = json.loads((tmp / "summary.json").read_text())
        lines = [json.loads(x) for x in (tmp / "est.jsonl").read_text().splitlines()]
    lat = np.array([r["latency_ms"] for r in lines]) if lines else np.zeros(1)
    return {
        "priority": priority,
        "seconds": stats.elapsed_s,
        "sent": stats.sent,
        "late_sends": stats.late,
        "scans": summary["scans"]["scans"],
        "estimates": len(lines),
        "rate_hz": summary["scans"]["scans"] / stats.elapsed_s,
        "dropped": summary["packets"]["dropped"],
        "lost": summary["packets"]["lost"],
        "incomplete": summary["scans"]["incomplete_scans"],
        "received": summary["packets"]["received"],
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
    }


def _row(name: str, t: Timings, ref: float) -> str:
    wall, cpu = np.asarray(t.wall) * 1e3, np.asarray(t.cpu) * 1e3
    p50, p99 = np.percentile(wall, 50), np.percentile(wall, 99)
    return (
        f"| {name} | {p50:.2f} | {p99:.2f} | {np.mean(wall):.2f} | {np.percentile(cpu, 50):.2f} | "
        f"{np.percentile(cpu, 99):.2f} | {np.mean(t.preempted):.0%} | {ref * 1e3 / p50:.2f}x |"
    )


def print_latency(
    lat: dict[str, Timings], image_only: Timings, kiss: Timings | None, header: str, witness: Timings | None = None
) -> None:
    ref = float(np.percentile(lat["torch"].wall, 50))
    print(header)
    print(
        "| backend | p50 [ms] | p99 [ms] | mean [ms] | CPU p50 [ms] | CPU p99 [ms] | scans preempted | "
        "speed-up vs PyTorch p50 |\n|---|---:|---:|---:|---:|---:|---:|---:|"
    )
    names = {
        "torch": "PyTorch fp32 (reference)",
        "onnx": "ONNX Runtime fp32",
        "onnx-int8": "ONNX Runtime int8 (fast path)",
        INT8_NORMAL: "int8 at normal priority (SCHED_OTHER), same run",
    }
    for name, timings in lat.items():
        print(_row(names[name], timings, ref))
    print(_row("(data image alone, warm cache)", image_only, ref))
    if witness is not None:
        print(_row("(quality witness alone, per pair: in every row above)", witness, ref))
    if kiss is not None:
        print(_row("KISS-ICP, per frame (same scans, full 360°)", kiss, ref))
    else:
        print("| KISS-ICP | not installed (extra `baseline`) | | | | | | |")


def print_accuracy(acc: dict) -> None:
    d = acc["diff"]
    print(f"\n## int8 vs fp32 ({acc['source']})\n")
    print("| | speed | yaw rate |\n|---|---:|---:|")
    print(f"| RMS int8 - fp32 | {d['rms'][0] * 3.6:.4f} km/h | {np.degrees(d['rms'][1]):.4f} deg/s |")
    print(f"| ... relative to the label std | {d['rel_rms'][0]:.3%} | {d['rel_rms'][1]:.3%} |")
    print(
        f"| spread (std) of the fp32 outputs | {acc['spread'][0] * 3.6:.4f} km/h | "
        f"{np.degrees(acc['spread'][1]):.4f} deg/s |"
    )
    if "rms_fp32" in acc:
        f, q = acc["rms_fp32"], acc["rms_int8"]
        print(f"| RMS error vs labels, fp32 | {f[0] * 3.6:.3f} km/h | {np.degrees(f[1]):.3f} deg/s |")
        print(f"| RMS error vs labels, int8 | {q[0] * 3.6:.3f} km/h | {np.degrees(q[1]):.3f} deg/s |")
        print(f"| int8 / fp32 error | {q[0] / f[0]:.4f} | {q[1] / f[1]:.4f} |")
    else:
        print(
            "\nWithout labels (no --store) this only shows the size of the difference; with random weights "
            "the outputs hardly vary, so pass a trained --checkpoint and a --store for a meaningful check."
        )


def print_live(live: dict) -> None:
    policy = "normal priority" if live["priority"] is None else f"under chrt -f {live['priority']}"
    print(f"\n## `lidarodom live` (int8, {policy}), replay at rate 1.0 for {live['seconds']:.1f} s\n")
    print(
        "| scans/s | scans | estimates | packets sent / received | dropped | lost | incomplete scans | "
        "latency p50 [ms] | p99 [ms] |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    )
    print(
        f"| {live['rate_hz']:.2f} | {live['scans']} | {live['estimates']} | {live['sent']} / {live['received']} | "
        f"{live['dropped']} | {live['lost']} | {live['incomplete']} | {live['latency_p50_ms']:.2f} | "
        f"{live['latency_p99_ms']:.2f} |"
    )


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, help="a trained checkpoint (default: random paper weights)")
    parser.add_argument("--store", type=Path, help="a dataset store for the accuracy check (labels)")
    parser.add_argument("--role", default="test", help="the store's sequences to evaluate on")
    parser.add_argument("--scans", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--core", type=int, help="CPU to pin to (default: the last allowed one)")
    parser.add_argument("--live-seconds", type=float, default=0.0, help="also measure `live` at rate 1.0")
    parser.add_argument(
        "--realtime",
        type=int,
        metavar="PRIORITY",
        help="time each block under SCHED_FIFO at this priority (1-99; needs root or CAP_SYS_NICE)",
    )
    parser.add_argument(
        "--period-ms",
        type=float,
        default=0.0,
        help="one scan per period, sleeping in between, as from a sensor (default 0: back to back)",
    )
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    import torch

    from lidarodom.export import (
        export_onnx,
        quantize_int8,
        store_calibration_pairs,
        synthetic_pairs,
    )
    from lidarodom.inference.predictor import Predictor

    core = pin_to_one_core(args.core)
    model, spec, mean, std, label = load_model(args.checkpoint)
    calibration = store_calibration_pairs(args.store, spec) if args.store else synthetic_pairs(spec, 32, seed=1)
    predictors = {
        b: Predictor(
            model, spec=spec, target_mean=mean, target_std=std, backend=b, threads=1, calibration_pairs=calibration
        )
        for b in BACKENDS
    }
    scans, scans_label = make_scans(args.scans)
    blocks = {b: (predictors[b], args.realtime) for b in BACKENDS}
    if args.realtime is not None:
        blocks[INT8_NORMAL] = (predictors["onnx-int8"], None)
    lat = measure_latency(blocks, scans, args.rounds, period_s=args.period_ms / 1e3)
    image_only = measure_image(scans, spec, args.rounds, priority=args.realtime)
    witness = measure_witness(scans, spec, args.rounds, priority=args.realtime)
    kiss = measure_kiss_icp(scans, max(1, args.rounds // 5), priority=args.realtime)
    policy = "SCHED_OTHER" if args.realtime is None else f"SCHED_FIFO {args.realtime} while timing"
    pacing = "back to back" if args.period_ms <= 0 else f"one scan per {args.period_ms:g} ms"
    print_latency(
        lat,
        image_only,
        kiss,
        f"## Per-scan latency, one core (CPU {core}, torch {torch.__version__}, {len(lat['torch'].wall)} "
        f"scans per backend, in alternating blocks, {pacing}; {policy}; load average "
        f"{os.getloadavg()[0]:.1f})\n\nModel: {label}; scans: {scans_label}, "
        f"{np.mean([len(s) for s in scans]):,.0f} points on average; latency = data image + network "
        "+ quality witness.\n",
        witness,
    )
    print_accuracy(accuracy(model, spec, mean, std, args.store, args.role, 64))
    if args.live_seconds > 0:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "m.int8.onnx"
            quantize_int8(export_onnx(model, None, spec=spec, target_mean=mean, target_std=std), calibration, path)
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))  # the child picks its own cores
            print_live(live_sustained(args.live_seconds, path, args.realtime))


if __name__ == "__main__":
    main()
