"""``lidarodom adapt``: a model adapted to a vehicle and sensor from recordings without ground truth.

The steps (docs/adapt.md), each cached in the run folder so that a killed run continues:

1. read every recording scans only (``truth=False``: poses and ground truth are never opened),
   build its data images and run the KISS-ICP teacher forward and backward (``RUN/cache``);
2. label (t, t-k) pairs with the teacher and drop the doubtful ones, saying why
   (:mod:`lidarodom.adapt.pairs`); refuse a recording with too few usable pairs;
3. simulate a rehearsal and a validation drive of the recordings' sensor (``RUN/rehearsal.store``);
4. refit the head's last layer with rehearsal and an anchor, the candidate chosen by the validation rule
   (:mod:`lidarodom.adapt.fit`);
5. fit the sigma factors on the held-out tails' teacher residuals, the teacher's noise
   accounted for (:mod:`lidarodom.adapt.calibrate`);
6. write ``RUN/best.pt`` (a checkpoint every command takes) and ``RUN/adapt_report.md``.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lidarodom.adapt.calibrate import fit_scale_with_noise, within_sigma
from lidarodom.adapt.config import AdaptConfig, AdaptError
from lidarodom.adapt.fit import Candidate, FitSet, fit_head, fit_set
from lidarodom.adapt.pairs import PairSet, drop_locked_teacher, make_pairs
from lidarodom.adapt.recordings import RecordingData, read_recordings
from lidarodom.adapt.run_folder import MIN_CALIBRATION_PAIRS, prepare_run, refuse_short
from lidarodom.models.checkpoint import Checkpoint, build_model, load_checkpoint, save_checkpoint

__all__ = ["AdaptError", "AdaptResult", "RecordingSummary", "adapt"]

log = logging.getLogger(__name__)


@dataclass
class RecordingSummary:
    """One sequence's row of the report."""

    label: str
    scans: int
    skipped: int
    usable_pairs: int  # one-scan teacher pairs kept (trained on or held out)
    dropped: dict[str, int]  # reason -> one-scan pairs dropped
    teacher_ms_per_scan: float
    before: dict  # agreement with the teacher, zero-shot: rms speed km/h, yaw deg/s, on held-out and all
    after: dict


@dataclass
class AdaptResult:
    run_dir: Path
    checkpoint: Path
    recordings: list[RecordingSummary]
    candidates: list[Candidate]
    chosen_candidate: int
    sigma_scale: tuple[float, float]
    calibration: dict  # held-out within 1 and 2 sigma (teacher noise included), speed and yaw
    pairs: dict[str, int]  # train, holdout, rehearsal, sim_val
    seconds: float
    sensor: str
    init: str = "default"
    series: dict = field(default_factory=dict)  # label -> arrays for the plots
    timings: dict = field(default_factory=dict)  # stage -> wall seconds


def _sensor_of(datas: list[RecordingData], ckpt: Checkpoint) -> str:
    named = Counter(d.sensor for d in datas if d.sensor)
    if len(named) > 1:
        log.warning("recordings of several sensors (%s): the rehearsal simulates the most common", dict(named))
    return named.most_common(1)[0][0] if named else (ckpt.sensors[0] if ckpt.sensors else "vlp16")


def _sim_sets(model, ckpt: Checkpoint, store: Path):
    """Rehearsal (train role, mirrored) and validation (val role) FitSets of the simulated store."""
    from lidarodom.data.dataset import PairDataset
    from lidarodom.data.store import open_store
    from lidarodom.training.head_refit import pooled_features

    out = []
    for role, mirror in (("train", True), ("val", False)):
        ds = PairDataset(open_store(store), roles=[role], mirror=mirror, spec=ckpt.image_spec)
        mean, std = np.asarray(ckpt.target_mean), np.asarray(ckpt.target_std)
        targets = torch.as_tensor((ds.reference_labels - mean) / std, dtype=torch.float32)
        out.append(FitSet(pooled_features(model, ds), targets) if len(ds) else None)
    return out


def _with_state(ckpt: Checkpoint, model, metrics: dict, sensor: str) -> Checkpoint:
    return dataclasses.replace(
        ckpt,
        model_state={k: v.detach().clone() for k, v in model.state_dict().items()},
        optimizer_state=None,
        schedule_state=None,
        rng_state=None,
        metrics=metrics,
        config={**ckpt.config, "model": {**ckpt.config.get("model", {}), "init": None}} if ckpt.config else {},
        sensors=sorted(set(ckpt.sensors) | ({sensor} if sensor else set())),
    )


def _predict(ckpt: Checkpoint, pairs: PairSet) -> tuple[np.ndarray, np.ndarray]:
    """SI estimates and the head's sigmas (the checkpoint's factors applied) of every pair."""
    from lidarodom.inference.predictor import Predictor

    predictor = Predictor.from_checkpoint(ckpt, source="the adapted model")
    predictor.honest_sigma = False  # the factors scale the head's own sigmas
    predictor.witness = False
    if not len(pairs):
        return np.zeros((0, 2)), np.zeros((0, 2))
    return predictor.predict_batch(pairs.x, return_sigma=True, period_s=pairs.dt)


def _agreement(pred: np.ndarray, pairs: PairSet, mask: np.ndarray) -> dict:
    from lidarodom.units import SI_TO_REPORT

    def rms(m):
        if not m.any():
            return [float("nan"), float("nan")]
        return (np.sqrt(np.mean((pred[m] - pairs.y[m]) ** 2, axis=0)) * SI_TO_REPORT).tolist()

    one = pairs.step == 1
    return {"holdout": rms(mask & one & pairs.holdout), "all": rms(mask & one)}


def _calibrate(adapted: Checkpoint, pairs: PairSet) -> tuple[np.ndarray, dict, dict]:
    """Sigma factors on the held-out pairs; the metrics they go into and the coverage they give.

    The one-scan pairs are used, all held-out pairs when those are fewer than
    :data:`MIN_CALIBRATION_PAIRS`; with fewer still, the initial model's factors are kept
    (a factor fitted on a few pairs of one straight stretch would promise far too much).
    A fitted factor may grow the initial one, never shrink it.
    """
    from lidarodom.inference.uncertainty import SIGMA_SCALE_KEYS, sigma_scale_from_metrics

    held = pairs.select(pairs.holdout & (pairs.step == 1))
    if len(held) < MIN_CALIBRATION_PAIRS:
        held = pairs.select(pairs.holdout)
    pred, sigma = _predict(adapted, held)
    initial = np.asarray(sigma_scale_from_metrics(adapted.metrics), np.float64)
    raw = sigma / initial
    fitted = len(held) >= MIN_CALIBRATION_PAIRS
    # Never below the initial factors: the student and the teacher share biases (both read the
    # scans without deskew), so residuals against the teacher understate the error against the
    # truth. On validation seeds a yaw factor shrunk from 0.74 to 0.49 cut the share of truth
    # errors within 1 sigma from 75 % to 59 % (BENCHMARKS.md, "Adapting to a vehicle").
    scale = np.maximum(fit_scale_with_noise(pred - held.y, raw, held.teacher_sigma), initial) if fitted else initial
    errors = pred - held.y
    calibration = {
        "pairs": len(held),
        "fitted": fitted,
        "within_1sigma": within_sigma(errors, raw * scale, held.teacher_sigma, k=1.0).tolist(),
        "within_2sigma": within_sigma(errors, raw * scale, held.teacher_sigma, k=2.0).tolist(),
    }
    return scale, dict(zip(SIGMA_SCALE_KEYS, map(float, scale))), calibration


def _summaries(datas, pairs: PairSet, before: np.ndarray, after: np.ndarray) -> list[RecordingSummary]:
    return [
        RecordingSummary(
            label=data.label,
            scans=len(data.times),
            skipped=len(data.skipped),
            usable_pairs=pairs.usable[r],
            dropped=dict(pairs.dropped[r]),
            teacher_ms_per_scan=data.teacher_ms_per_scan,
            before=_agreement(before, pairs, pairs.recording == r),
            after=_agreement(after, pairs, pairs.recording == r),
        )
        for r, data in enumerate(datas)
    ]


def _series(datas, pairs: PairSet, before: np.ndarray, after: np.ndarray) -> dict:
    out = {}
    for r, data in enumerate(datas):
        m = (pairs.recording == r) & (pairs.step == 1)
        out[data.label] = {
            "t": pairs.t[m],
            "teacher": pairs.y[m],
            "before": before[m],
            "after": after[m],
            "holdout": pairs.holdout[m],
        }
    return out


def _load_init(init) -> tuple[Checkpoint, torch.nn.Module]:
    from lidarodom.models.bundled import resolve_model_path

    ckpt = load_checkpoint(resolve_model_path(init))
    model = build_model(ckpt)
    if getattr(model, "sigma_head", None) is None or not hasattr(model, "head_forward"):
        raise AdaptError(
            f"--init {init}: a {ckpt.model_name} without a sigma head cannot be adapted; "
            "adapt refits a corrnet's head (the bundled model is one)"
        )
    return ckpt, model


def _fit(model, ckpt: Checkpoint, pairs: PairSet, store: Path, cfg: AdaptConfig, on_stage, on_step):
    """Features of every set, then the head's fit; (candidates, the chosen one, pair counts)."""
    mean, std = ckpt.target_mean, ckpt.target_std
    train_pairs, held_pairs = pairs.select(~pairs.holdout), pairs.select(pairs.holdout)
    train = fit_set(model, train_pairs.x, train_pairs.y, train_pairs.dt, mean, std, mirror=True)
    holdout = fit_set(model, held_pairs.x, held_pairs.y, held_pairs.dt, mean, std, mirror=False)
    rehearsal, sim_val = _sim_sets(model, ckpt, store)
    optim = ckpt.config.get("optim", {}) if ckpt.config else {}
    weights = tuple(optim.get("target_weights", (1.0, 1.0)))  # the training's, so the scores weigh alike
    if on_stage:
        on_stage("refitting the last layer", len(cfg.anchors) + 1)
    tick = (lambda _row: on_step()) if on_step else None
    rows, chosen = fit_head(model, train, rehearsal, holdout, sim_val, cfg, target_weights=weights, on_candidate=tick)
    counts = {
        "train": len(train_pairs),
        "holdout": len(held_pairs),
        "rehearsal": len(rehearsal) if rehearsal else 0,
        "sim_val": len(sim_val) if sim_val else 0,
    }
    return rows, chosen, counts


def _adapted_checkpoint(ckpt, model, pairs, sensor, record) -> tuple[Checkpoint, np.ndarray, dict]:
    """The adapted checkpoint with its sigma factors fitted and its record; (checkpoint, factors, calibration)."""
    adapted = _with_state(ckpt, model, dict(ckpt.metrics), sensor)
    scale, sigma_metrics, calibration = _calibrate(adapted, pairs)
    record = {**record, "sigma_calibration": calibration}
    metrics = {**sigma_metrics, **_holdout_rms(adapted, pairs), "adaptation": record}
    return dataclasses.replace(adapted, metrics=metrics), scale, calibration


def adapt(
    recordings: list[str | os.PathLike],
    out: str | os.PathLike,
    *,
    init: str | os.PathLike = "default",
    config: AdaptConfig | None = None,
    fmt: str = "auto",
    force: bool = False,
    on_stage: Callable[[str, int], None] | None = None,
    on_step: Callable[[], None] | None = None,
) -> AdaptResult:
    """Adapt ``init`` (a checkpoint or ``default``) to ``recordings`` without their ground truth; see the module.

    ``on_stage(description, total)`` starts a stage of a progress bar, ``on_step()`` advances it.
    """
    from lidarodom.adapt.rehearsal import rehearsal_store
    from lidarodom.adapt.report import write_report

    clock, cfg, run_dir = _Clock(), config or AdaptConfig(), Path(out)
    if cfg.labels != "teacher":
        raise AdaptError(f"labels {cfg.labels!r}: only the teacher ships (docs/adapt.md, 'The two label sources')")
    if not recordings:
        raise AdaptError("no recording given: adapt needs at least one recording of scans")
    ckpt, model = _load_init(init)
    prepare_run(run_dir, cfg, [str(r) for r in recordings], str(init), force)
    datas = read_recordings(
        list(recordings),
        spec=ckpt.image_spec,
        cache=run_dir / "cache",
        fmt=fmt,
        max_range_m=cfg.max_range_m,
        on_sequence=on_stage,
        on_scan=on_step,
    )
    pairs = make_pairs(
        datas, steps=cfg.steps, max_displacement_m=cfg.max_displacement_m, holdout_fraction=cfg.holdout_fraction
    )
    pairs = drop_locked_teacher(pairs, _predict(ckpt, pairs)[0][:, 0])
    refuse_short(datas, pairs)
    clock.lap("images and teacher")
    sensor = _sensor_of(datas, ckpt)
    if on_stage:
        on_stage("simulating the rehearsal drives", cfg.rehearsal_frames + cfg.validation_frames)
    store = rehearsal_store(
        run_dir,
        sensor,
        spec=ckpt.image_spec,
        rehearsal_frames=cfg.rehearsal_frames,
        validation_frames=cfg.validation_frames,
        on_progress=(lambda *_: on_step()) if on_step else None,
    )
    clock.lap("rehearsal simulation")
    rows, chosen, counts = _fit(model, ckpt, pairs, store, cfg, on_stage, on_step)
    clock.lap("features and fit")
    record = {
        "init": str(init),
        "recordings": [str(r) for r in recordings],
        "labels": cfg.labels,
        "poses_read": False,
        "chosen_candidate": chosen.index,
        "sensor": sensor,
        "pairs": counts,
        "config": cfg.model_dump(),
    }
    adapted, scale, calibration = _adapted_checkpoint(ckpt, model, pairs, sensor, record)
    one_scan = pairs.select(pairs.step == 1)  # what the report and the plots show
    before, after = _predict(ckpt, one_scan)[0], _predict(adapted, one_scan)[0]
    clock.lap("calibration and report")
    result = AdaptResult(
        run_dir=run_dir,
        checkpoint=run_dir / "best.pt",
        recordings=_summaries(datas, one_scan, before, after),
        candidates=rows,
        chosen_candidate=chosen.index,
        sigma_scale=(float(scale[0]), float(scale[1])),
        calibration=calibration,
        pairs=counts,
        seconds=clock.total(),
        sensor=sensor,
        init=str(init),
        series=_series(datas, one_scan, before, after),
        timings=clock.laps,
    )
    write_report(result, cfg)
    save_checkpoint(adapted, run_dir / "best.pt")  # last: its presence means the run finished
    return result


class _Clock:
    """Wall time of each stage, for the report and the benchmark's cost column."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = round(now - self.last, 2)
        self.last = now

    def total(self) -> float:
        return time.perf_counter() - self.start


def _holdout_rms(adapted: Checkpoint, pairs: PairSet) -> dict:
    """The held-out tails' RMS against the teacher: the constant sigma a writer falls back on."""
    from lidarodom.units import SI_TO_REPORT

    held = pairs.select(pairs.holdout & (pairs.step == 1))
    if not len(held):
        return {}
    pred, _ = _predict(adapted, held)
    rms = np.sqrt(np.mean((pred - held.y) ** 2, axis=0)) * SI_TO_REPORT
    return {"val_rms_speed_kmh": float(rms[0]), "val_rms_yaw_degs": float(rms[1])}
