"""The one predictor: speed and yaw rate from scans (streaming) or from stored pairs (offline).

    predictor = Predictor.from_checkpoint("RUN/best.pt", backend="onnx-int8")
    for points, stamp in scans:
        est = predictor.update(points, stamp)  # None for the first scan
        if est: print(est.speed, est.yaw_rate)  # m/s, rad/s

    offline = Predictor.from_checkpoint("RUN/best.pt", device="cuda", mirror=True)
    pred = offline.predict_dataset(PairDataset(store, roles=["test"]))  # (N, 2) m/s, rad/s

Streaming: the predictor keeps the previous scan's data image; a new scan is imaged
once and paired with it (channel 0 = t, channel 1 = t-1).  A pair whose scans are
further apart than ``max_gap_s`` (lost scans, a sensor restart) or out of order is
not a transition the network was trained on: the predictor starts over instead
(``update`` returns None and ``resets`` counts it).

Offline: ``predict_batch`` on pairs, ``predict_dataset`` on a
:class:`~lidarodom.data.dataset.PairDataset` (the trainer's validation, the evaluation).
``mirror=True`` averages each prediction with the un-mirrored prediction of the
mirrored pair (speed kept, yaw rate negated), which cancels any left/right bias of
the network; it applies to every path and doubles the network's cost.

Finite estimates or a refusal (:mod:`lidarodom.inference.finite`): a loaded model is run
once on a probe pair, and every batch after that is checked; NaN or ±inf raises
:class:`~lidarodom.inference.finite.NonFiniteEstimateError` (a ValueError) naming the
model's file (``source``) and the pair, and is never returned as an estimate.

Uncertainty: a network with a sigma head (``sigma=True``) gives each estimate its own
standard deviation (``Estimate.speed_sigma`` / ``yaw_rate_sigma``; ``predict_batch(...,
return_sigma=True)``), scaled by the checkpoint's ``sigma_scale`` (fitted on the validation
drive by the trainer, :func:`lidarodom.inference.uncertainty.fit_sigma_scale`).  Without a
head, estimates carry none and writers fall back to ``model_sigma`` (the validation RMS).

Backends (:mod:`lidarodom.inference.backends`): ``torch`` (the reference, on any torch
``device``), ``onnx`` (ONNX Runtime fp32, equal within 1e-4 relative) and
``onnx-int8`` (static int8 quantisation, the fast path; see :mod:`lidarodom.export`).
ONNX Runtime runs on ``threads`` CPU threads (1 by default: the latency of one scan
on one core is what a vehicle computer budgets); for ``torch``, ``threads`` sets
torch's process-wide thread count, and None (the default) leaves it alone.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lidarodom.image import ImageSpec, make_image, mirror_image
from lidarodom.inference.backends import BACKENDS, Runner, make_runner, model_device
from lidarodom.inference.estimate import Estimate, as_vector2, is_tensor
from lidarodom.inference.finite import PROBE_WHERE, NonFiniteEstimateError, check_finite, pair_name, probe_pair
from lidarodom.inference.quality import honest_sigma, image_flow, pair_quality
from lidarodom.inference.refine import RefineConfig, refine_estimates
from lidarodom.inference.register import RegisterConfig, accepted_motion, register_estimates, warm_up_registration
from lidarodom.inference.scan_period import ScanPeriod
from lidarodom.inference.uncertainty import ModelSigma, sigma_from_metrics, sigma_scale_from_metrics, sigma_to_si
from lidarodom.labels import REFERENCE_PERIOD_S, from_reference_period, mirror_labels

if TYPE_CHECKING:  # torch is imported where a model runs: an exported graph (live's start) needs none of it
    from collections.abc import Sequence

    import torch
    from torch import nn

    from lidarodom.data.dataset import PairDataset
    from lidarodom.models.checkpoint import Checkpoint

__all__ = ["BACKENDS", "DEFAULT_MAX_GAP_S", "Estimate", "NonFiniteEstimateError", "Predictor"]

# None: 1.5 of the recording's own scan period once it is known (at 10 Hz 0.15 s: jitter passes, a lost
# scan resets), before that 1.5 periods of the slowest rate served, 5 Hz (inference/scan_period.py)
DEFAULT_MAX_GAP_S = None


class Predictor:
    """A network, the ImageSpec it reads, its target normalisation, and the previous image."""

    def __init__(
        self,
        model: nn.Module | None = None,
        *,
        spec: ImageSpec,
        target_mean,
        target_std,
        backend: str = "torch",
        device: str | torch.device | None = None,
        mirror: bool = False,
        threads: int | None = None,
        max_gap_s: float | None = DEFAULT_MAX_GAP_S,
        calibration_pairs: np.ndarray | None = None,
        runner: Runner | None = None,
        model_sigma: ModelSigma | None = None,
        sigma_scale=(1.0, 1.0),
        source: str = "the model",
        sensors: Sequence[str] = (),
        honest_sigma: bool = True,
        witness: bool = True,
    ) -> None:
        """Either ``model`` (run with ``backend``, exported on the fly for the ONNX ones) or a ready ``runner``.

        ``device``: where the torch backend runs; the model must already be there
        (None: wherever its parameters are).  The ONNX backends run on the CPU.
        ``calibration_pairs`` (N, 2, H, W) set the int8 activation ranges; without them
        synthetic street scans are used (see :func:`lidarodom.export.synthetic_pairs`).
        ``model_sigma``: the model's constant sigma (its validation RMS), for the covariance of
        estimates that carry none (:mod:`lidarodom.inference.uncertainty`).
        ``sigma_scale``: (speed, yaw rate) factors on a sigma head's standard deviations.
        ``source``: what the model is (its file), for the error on a non-finite estimate.
        ``sensors``: those of the model's training data, for the sensor rule (:func:`lidarodom.sensors.sensor_rule`).
        ``honest_sigma``: widen the sigma head's sigmas by the quality's witness
        (:func:`lidarodom.inference.quality.honest_sigma`); False gives the head's own.
        ``witness=False`` skips the witness altogether (no quality: NaN, sigmas the head's own),
        for the trainer's validation and ``calibrate``, which need neither.
        """
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
        self.spec, self.backend, self.mirror = spec, backend, bool(mirror)
        self.max_gap_s = None if max_gap_s is None else float(max_gap_s)
        if device is not None or model is not None:
            import torch

            self.device = torch.device(device) if device is not None else model_device(model)
        else:
            self.device = "cpu"  # a ready runner (an ONNX graph): no torch needed
        self.mean, self.std = as_vector2(target_mean), as_vector2(target_std)
        if runner is None:
            if model is None:
                raise ValueError("Predictor needs a model or a runner")
            runner = make_runner(
                model,
                backend,
                spec,
                self.mean,
                self.std,
                device=self.device,
                threads=threads,
                calibration_pairs=calibration_pairs,
            )
        self._run = runner
        self.model_sigma = model_sigma
        self.sigma_scale = as_vector2(sigma_scale)
        self.source = str(source)
        self.sensors = tuple(sensors)
        self.honest_sigma = bool(honest_sigma)
        self.witness = bool(witness)
        self.cached_graph: Path | None = None  # the graph file a cached start loaded (from_checkpoint(cache=True))
        self.cache_hit = False
        self._previous: np.ndarray | None = None
        self._previous_stamp: float | None = None
        # coarse to fine beyond the network's reach (inference/refine.py); None or enabled=False: off
        self.refine: RefineConfig | None = RefineConfig()
        # then registration of the raw scans from that estimate (inference/register.py); None: off
        self.register: RegisterConfig | None = RegisterConfig()
        self._previous_points: np.ndarray | None = None
        self._previous_motion: np.ndarray | None = None  # (1, 2) SI: the last pair's registration if accepted
        self._period = ScanPeriod(self.max_gap_s)
        self.resets = 0  # starts over after a gap or a step back in time
        self.refined = self.refused = 0  # estimates refined beyond the network's reach; of those, refused
        self.registered = self.register_refused = 0  # pairs registered on their scans; of those, refused
        self.scans = 0

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def from_checkpoint(
        cls,
        path: Checkpoint | str | os.PathLike,
        *,
        backend: str = "torch",
        threads: int | None = None,
        max_gap_s: float | None = DEFAULT_MAX_GAP_S,
        calibration_pairs: np.ndarray | None = None,
        device: str | torch.device = "cpu",
        mirror: bool = False,
        cache: bool = False,
        source: str | os.PathLike | None = None,
    ) -> Predictor:
        """A predictor for a training checkpoint (a loaded one, or a ``.pt`` loaded with ``weights_only=True``).

        Refused (:class:`NonFiniteEstimateError`) when its estimate of a probe pair is not finite;
        ``source`` names the model in that error (default: the file given).

        ``cache=True`` with an ONNX backend and a checkpoint file: the exported graph is
        kept beside the checkpoint and reused while the checkpoint and the export settings
        stay the same (:mod:`lidarodom.inference.graph_cache`); ``cached_graph`` then
        names the file and ``cache_hit`` says whether this start found it.
        """
        source = str(source or (path if isinstance(path, (str, os.PathLike)) else "the checkpoint"))
        on_cpu = str(device).split(":")[0] == "cpu"
        cacheable = isinstance(path, (str, os.PathLike)) and calibration_pairs is None and on_cpu
        if cache and backend in ("onnx", "onnx-int8") and cacheable:  # before torch is imported: ~2 s
            if str(path) == "default":  # the bundled model (models/ imports torch: only for the word)
                from lidarodom.models.bundled import resolve_model_path

                path = resolve_model_path(path)
            return cls._from_cached_graph(
                Path(path), backend, threads=threads, max_gap_s=max_gap_s, mirror=mirror, source=source
            )
        from lidarodom.models.checkpoint import Checkpoint, build_model, load_checkpoint

        ckpt = path if isinstance(path, Checkpoint) else load_checkpoint(path)
        return cls(
            build_model(ckpt, device=device),
            spec=ckpt.image_spec,
            target_mean=ckpt.target_mean,
            target_std=ckpt.target_std,
            backend=backend,
            device=device,
            mirror=mirror,
            threads=threads,
            max_gap_s=max_gap_s,
            calibration_pairs=calibration_pairs,
            model_sigma=sigma_from_metrics(ckpt.metrics),
            sigma_scale=sigma_scale_from_metrics(ckpt.metrics),
            source=source,
            sensors=ckpt.sensors,
        )._probed()

    @classmethod
    def _from_cached_graph(cls, path: Path, backend: str, **kwargs) -> Predictor:
        from lidarodom.inference.graph_cache import cached_graph

        def export() -> bytes:  # only on a cache miss: torch is imported here, not for a cached graph
            from lidarodom.inference.backends import export_graph
            from lidarodom.models.checkpoint import build_model, load_checkpoint

            ckpt = load_checkpoint(path)
            mean, std = as_vector2(ckpt.target_mean), as_vector2(ckpt.target_std)
            model = build_model(ckpt)
            return export_graph(
                model,
                backend,
                ckpt.image_spec,
                mean,
                std,
                model_name=ckpt.model_name,
                model_kwargs=ckpt.model_kwargs,
                metrics=ckpt.metrics,
                sensors=ckpt.sensors,
            )

        graph, hit = cached_graph(path, backend, export)
        predictor = cls.from_onnx(graph, **kwargs)
        predictor.cached_graph, predictor.cache_hit = (graph if isinstance(graph, Path) else None), hit
        return predictor

    @classmethod
    def from_onnx(
        cls,
        path: str | os.PathLike | bytes,
        *,
        threads: int | None = None,
        max_gap_s: float | None = DEFAULT_MAX_GAP_S,
        mirror: bool = False,
        source: str | None = None,
    ) -> Predictor:
        """A predictor for a graph written by ``lidarodom export`` (fp32 or int8; spec in its metadata).

        Refused as :meth:`from_checkpoint` is; ``source`` names it (default: the file given).
        """
        from lidarodom.export import onnx_session, run_onnx, session_info

        session = onnx_session(path, threads=threads or 1)
        info = session_info(session)
        backend = "onnx-int8" if info.get("precision") == "int8" else "onnx"
        return cls(
            spec=info.spec,
            target_mean=info["target_mean"],
            target_std=info["target_std"],
            backend=backend,
            mirror=mirror,
            max_gap_s=max_gap_s,
            runner=lambda x: run_onnx(session, x),
            model_sigma=sigma_from_metrics(info.get("metrics")),
            sigma_scale=sigma_scale_from_metrics(info.get("metrics")),
            source=source or (str(path) if not isinstance(path, bytes) else "the ONNX graph"),
            sensors=info.get("sensors") or (),
        )._probed()

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        *,
        backend: str = "torch",
        threads: int | None = None,
        max_gap_s: float | None = DEFAULT_MAX_GAP_S,
        mirror: bool = False,
        cache: bool = False,
    ) -> Predictor:
        """``from_onnx`` for ``.onnx`` files (``backend`` is then the file's), else ``from_checkpoint``."""
        if str(path) != "default" and Path(path).suffix.lower() == ".onnx":
            return cls.from_onnx(path, threads=threads, max_gap_s=max_gap_s, mirror=mirror)
        return cls.from_checkpoint(
            path, backend=backend, threads=threads, max_gap_s=max_gap_s, mirror=mirror, cache=cache
        )

    # -- streaming --------------------------------------------------------------------------
    def warm_up(self, runs: int = 3) -> None:
        """Run the data image and the network a few times on dummy data (state unchanged).

        The first calls compile the image kernel (numba) and let ONNX Runtime plan its
        memory; without this the first live scan waits hundreds of milliseconds.
        """
        pair = probe_pair(self.spec)
        for _ in range(max(1, runs)):
            self._run(pair)
        if self.register is not None and self.register.enabled:  # its kernels compile, scipy loads
            warm_up_registration(self.register)

    def _probed(self) -> Predictor:
        """This predictor, once its estimate of the probe pair is finite (else NonFiniteEstimateError)."""
        self._predict_si(probe_pair(self.spec), lambda _k: PROBE_WHERE)
        return self

    @property
    def last_image(self) -> np.ndarray | None:
        """The data image of the latest scan (channel 1 of the next pair), None after a reset."""
        return self._previous

    def use_refinement(self, enabled: bool = True) -> Predictor:
        """Both stages on the raw scans on (their default settings) or off: coarse to fine beyond the
        network's reach (:attr:`refine`) and registration (:attr:`register`); returns self."""
        self.refine, self.register = RefineConfig(enabled=enabled), RegisterConfig(enabled=enabled)
        return self

    def reset(self) -> None:
        """Forget the previous scan: the next update starts a new sequence."""
        self._previous, self._previous_stamp, self._previous_points = None, None, None
        self._previous_motion = None
        self._period.reset()

    def update(self, points: np.ndarray, stamp: float) -> Estimate | None:
        """Image ``points`` (N, >=3, sensor frame) taken at ``stamp`` [s]; the estimate since the previous scan.

        None for the first scan, and after a gap longer than ``max_gap_s`` or a stamp
        that is not after the previous one (the pair would not be one scan period); the estimate is
        brought to SI at the recording's own period (the median of its recent steps: any scan rate).

        With refinement on (``refine``, :mod:`lidarodom.inference.refine`) the array ``points`` is
        kept until the next update, which may warp it: pass each scan in an array of its own (every
        reader and decoder of this package does), not a buffer that is refilled in place.
        """
        start = time.perf_counter()
        image = make_image(points, spec=self.spec)
        return self._advance(image, float(stamp), start, points)

    def update_image(self, image: np.ndarray, stamp: float) -> Estimate | None:
        """:meth:`update` for a scan already imaged with this predictor's spec."""
        if tuple(image.shape) != self.spec.shape:
            raise ValueError(f"image {image.shape} does not match the spec {self.spec.name!r} {self.spec.shape}")
        return self._advance(np.asarray(image, np.float32), float(stamp), time.perf_counter())

    def _advance(self, image: np.ndarray, stamp: float, start: float, points=None) -> Estimate | None:
        self.scans += 1
        previous, previous_stamp, previous_points = self._previous, self._previous_stamp, self._previous_points
        self._previous, self._previous_stamp = image, stamp
        registering = self.register is not None and self.register.enabled
        refining = points is not None and (registering or (self.refine is not None and self.refine.enabled))
        # kept, not copied (copying x, y, z of an HDL-64E scan costs 1.4 ms a scan): see update's docstring
        self._previous_points = points if refining else None
        if previous is None:
            return None
        dt = stamp - previous_stamp
        period = self._period.observe(dt)
        if period is None:
            self.resets += 1
            self._previous_motion = None
            return None
        pair = np.stack([image, previous])[None]  # (1, 2, H, W), channel 0 = t
        out, sigma, quality = self._predict_si(pair, lambda _k: f"the scan at t={stamp:.6f} s", period)
        if previous_points is not None and self.refine is not None and self.refine.enabled:
            plain = (out, sigma, quality)
            out, sigma, quality, steps, accepted = refine_estimates(
                self, pair, [previous_points], plain, period, self.refine
            )
            self.refined += int(steps[0] > 0)
            self.refused += int(steps[0] > 0 and not accepted[0])
        if registering and points is not None and previous_points is not None:
            plain = (out, sigma, quality)
            out, sigma, quality, (found,) = register_estimates(
                [previous_points], [points], plain, np.array([dt]), self.register, self._previous_motion, periods=period
            )
            self.registered += 1
            self.register_refused += int(not found.accepted)
            self._previous_motion = accepted_motion(found)
        else:
            self._previous_motion = None
        speed_sigma, yaw_sigma = (float(v) for v in sigma[0]) if sigma is not None else (None, None)
        latency = time.perf_counter() - start
        return Estimate(
            float(out[0, 0]),
            float(out[0, 1]),
            stamp,
            latency,
            dt,
            speed_sigma,
            yaw_sigma,
            quality=float(quality[0]) if self.witness else None,
        )

    # -- offline ----------------------------------------------------------------------------
    def predict_batch(
        self,
        pairs: np.ndarray | torch.Tensor,
        *,
        batch_size: int = 256,
        return_sigma: bool = False,
        period_s=REFERENCE_PERIOD_S,
        return_quality: bool = False,
    ):
        """Pairs (B, 2, H, W) or (2, H, W) -> (B, 2) float64: speed m/s, yaw rate rad/s.

        ``period_s``: the pairs' scan period, one value or (B,) [s] (default 0.1 s, 10 Hz).
        ``return_sigma=True``: a tuple (estimates, sigmas), sigmas (B, 2) in m/s and rad/s,
        or None when the network has no sigma head; ``return_quality=True`` appends the (B,)
        qualities in [0, 1] (:mod:`lidarodom.inference.quality`).
        """
        x = self._as_pairs(pairs)
        period = np.broadcast_to(np.asarray(period_s, np.float64).reshape(-1), (len(x),))
        parts = [
            self._predict_si(
                np.ascontiguousarray(x[a : a + batch_size]),
                lambda k, a=a: f"pair {a + k} of the batch",
                period[a : a + batch_size],
            )
            for a in range(0, len(x), batch_size)
        ]
        out = np.concatenate([p[0] for p in parts]) if parts else np.empty((0, 2))
        quality = np.concatenate([p[2] for p in parts]) if parts else np.empty(0)
        has_sigma = bool(parts) and parts[0][1] is not None
        sigma = np.concatenate([p[1] for p in parts]) if has_sigma else None
        result = (out,) + ((sigma,) if return_sigma else ()) + ((quality,) if return_quality else ())
        return result if len(result) > 1 else out

    def predict_dataset(
        self, dataset: PairDataset, *, batch_size: int = 512, return_sigma: bool = False, return_quality: bool = False
    ):
        """Predictions (len(dataset), 2) in SI, in the dataset's sample order; its spec must be the model's.

        Each at its sequence's own scan period (``PairDataset.nominal_periods``).
        ``return_sigma``, ``return_quality``: as for :meth:`predict_batch`.
        """
        from lidarodom.data.dataset import check_spec

        check_spec(self.spec, dataset.spec)
        out, sigma, quality = np.empty((len(dataset), 2)), None, np.empty(len(dataset))
        periods = dataset.nominal_periods
        for a in range(0, len(dataset), batch_size):
            x = self._as_pairs(dataset.get_batch(np.arange(a, min(a + batch_size, len(dataset))))[0])
            pred, pred_sigma, q = self._predict_si(x, lambda k, a=a: pair_name(dataset, a + k), periods[a : a + len(x)])
            out[a : a + len(x)], quality[a : a + len(x)] = pred, q
            if pred_sigma is not None:
                sigma = np.empty((len(dataset), 2)) if sigma is None else sigma
                sigma[a : a + len(x)] = pred_sigma
        result = (out,) + ((sigma,) if return_sigma else ()) + ((quality,) if return_quality else ())
        return result if len(result) > 1 else out

    def predict_scans(self, scans, stamps) -> list[Estimate | None]:
        """:meth:`update` over a sequence of scans from a fresh state (the offline twin of ``live``)."""
        self.reset()
        return [self.update(points, stamp) for points, stamp in zip(scans, stamps)]

    def network_per_scan(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The network's own reading of pairs (B, 2, H, W): motion per scan (B, 2) [m, rad] and its
        sigma per scan (None without a sigma head); unclamped, unmirrored (what refinement reads)."""
        out, sigma = self._to_si(self._run(np.ascontiguousarray(pairs, np.float32)))
        check_finite(out, source=self.source, where=lambda k: f"warped pair {k} of a refinement")
        return out * REFERENCE_PERIOD_S, None if sigma is None else sigma * REFERENCE_PERIOD_S

    def _as_pairs(self, pairs) -> np.ndarray:
        """(B, 2, H, W) or (2, H, W) numpy or torch -> contiguous float32 (B, 2, H, W) of this spec."""
        x = pairs.detach().cpu().numpy() if is_tensor(pairs) else pairs
        x = np.asarray(x, np.float32)
        x = x[None] if x.ndim == 3 else x
        if x.ndim != 4 or tuple(x.shape[1:]) != (2, *self.spec.shape):
            raise ValueError(
                f"pairs {x.shape} do not match the model's spec {self.spec.name!r}: "
                f"expected (B, 2, {self.spec.shape[0]}, {self.spec.shape[1]})"
            )
        return np.ascontiguousarray(x)

    def _predict_si(
        self, x: np.ndarray, where, period=REFERENCE_PERIOD_S
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Contiguous float32 pairs -> (B, 2) float64 in SI at ``period`` (scalar or (B,) s), mirror-averaged
        when asked for, speed >= 0, their (B, 2) sigmas in SI (None without a sigma head; widened by
        :func:`~lidarodom.inference.quality.honest_sigma`) and (B,) qualities; ``where(k)`` names pair k
        in the error on a non-finite estimate (checked before the clamp, which would hide -inf as 0)."""
        out, sigma = self._to_si(self._run(x))
        check_finite(out, source=self.source, where=where)
        if self.mirror:
            mirrored, mirrored_sigma = self._to_si(self._run(mirror_image(x)))
            check_finite(mirrored, source=self.source, where=lambda k: f"the mirror image of {where(k)}")
            out = 0.5 * (out + mirror_labels(mirrored))
            if sigma is not None:  # the two errors are nearly the same error: the mean sigma, not a smaller one
                sigma = 0.5 * (sigma + mirrored_sigma)
        # Speed is the odometer's magnitude: never below zero.  The regression can overshoot
        # into negative values at a standstill; the nearest physical value is 0.
        out[:, 0] = np.maximum(out[:, 0], 0.0)
        period = np.broadcast_to(np.asarray(period, np.float64).reshape(-1), (len(x),))
        out = from_reference_period(out, period)  # the network reads motion per scan (labels.py)
        sigma = None if sigma is None else from_reference_period(sigma, period)
        if not self.witness:
            return out, sigma, np.full(len(x), np.nan)
        flow = image_flow(x, spec=self.spec)
        fallback = None
        if sigma is None and self.model_sigma is not None:  # a model without a sigma head: its validation RMS
            fallback = np.array([[self.model_sigma.speed, self.model_sigma.yaw_rate]])
        quality = pair_quality(out, sigma if sigma is not None else fallback, period, flow)
        if sigma is not None and self.honest_sigma:
            sigma = honest_sigma(out, sigma, period, flow)
        return out, sigma, quality

    def _to_si(self, outputs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        outputs = np.asarray(outputs, np.float64)  # (B, 2), or (B, 4) with a sigma head
        sigma = sigma_to_si(outputs[:, 2:4], self.std, self.sigma_scale) if outputs.shape[1] == 4 else None
        return outputs[:, :2] * self.std + self.mean, sigma
