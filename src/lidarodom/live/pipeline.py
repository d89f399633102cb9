"""From Velodyne datagrams to estimates: gate, stream decoder, revolution checks, predictor.

:class:`LivePipeline.feed` is synchronous and socket-free (the tests drive it
directly); :func:`run_live` connects it to a :class:`~lidarodom.live.receiver.UdpReceiver`.

The stream decoder (``velodyne_decoder.StreamDecoder``) returns a revolution when
the first packet of the next one arrives.  A revolution is dropped (counted in
``incomplete_scans``) when more than ``max_lost_fraction`` of its packets were lost;
after a sensor restart the decoder is replaced, so a half-assembled revolution from
before the restart never reaches the network.  The scan's time is the sensor's
(``TimePair.device``: the packet clock, end of the sweep), so pairing does not
depend on network jitter.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from lidarodom.inference.estimate import QUANTITY_FIELDS, field_name, reported_quality
from lidarodom.inference.motion_filter import MotionFilter
from lidarodom.inference.motion_smoother import FixedLagSmoother
from lidarodom.inference.predictor import Estimate, Predictor
from lidarodom.inference.uncertainty import ModelSigma, output_sigma, report_sigma
from lidarodom.live.packets import PacketCounters, PacketGate, Verdict
from lidarodom.optional import require
from lidarodom.sensors import get_sensor, packet_sensors
from lidarodom.units import SI_TO_REPORT

__all__ = ["LiveEstimate", "LivePipeline", "ScanCounters", "estimate_record", "require_decoder", "run_live"]

log = logging.getLogger(__name__)


def require_decoder():
    """The ``velodyne_decoder`` module, or ImportError with the install hint."""
    return require("velodyne_decoder", extra="pcap", purpose="live Velodyne input needs the 'pcap' extra")


@dataclass
class ScanCounters:
    scans: int = 0  # revolutions out of the decoder
    incomplete_scans: int = 0  # dropped: too many of their packets lost
    partial_scans: int = 0  # dropped: the first revolution after a (re)start, cut short by the cut angle
    empty_scans: int = 0  # dropped: no point at all
    estimates: int = 0
    invalid_estimates: int = 0  # of those, estimates that are not valid (quality below VALID_QUALITY)
    sequence_starts: int = 0  # scans that started a new pair sequence (first, after a gap, a restart)
    errors: int = 0  # decoder or predictor exceptions (logged, never raised)


@dataclass(frozen=True)
class LiveEstimate:
    """An estimate with the live context: sensor time and host-side latency."""

    estimate: Estimate
    sensor_time: float  # s, the sensor clock (hour of the host clock + packet microseconds)
    latency_s: float  # from the arrival of the packet that completed the scan to the estimate
    points: int


def estimate_record(
    item: LiveEstimate,
    fallback_sigma: ModelSigma | None = None,
    motion_filter: MotionFilter | None = None,
    smoother: FixedLagSmoother | None = None,
) -> dict:
    """One JSON line: sensor time [s], speed [km/h], yaw rate [deg/s], their sigmas, quality, valid, latency [ms].

    The names are docs/conventions.md's ("Field names"; :func:`~lidarodom.inference.estimate.field_name`):
    ``sensor_time``, ``speed_kmh``, ``yaw_rate_degs``, ``speed_kmh_sigma``, ``yaw_rate_degs_sigma``,
    ``sigma_source``, ``quality``, ``valid``, ``latency_ms``, ``dt``, ``points``.

    The sigmas are the estimate's own (a sigma head's), else ``fallback_sigma`` (the validation
    RMS); null when there is none or it is not finite and positive (``sigma_source`` says which).
    ``quality`` is the estimate's (null when unknown), ``valid`` its :attr:`Estimate.valid`: a
    consumer drops the lines with ``valid`` false.  The filter and the smoother weigh an estimate
    that is not valid by its inflated sigma (:func:`~lidarodom.inference.uncertainty.output_sigma`).
    ``motion_filter``: also ``speed_kmh_filtered`` and ``yaw_rate_degs_filtered``, the estimate
    through that causal filter (updated here, so one filter per stream, every estimate in order).
    ``smoother``: also ``smoothed_sensor_time``, ``speed_kmh_smoothed`` and ``yaw_rate_degs_smoothed``:
    the estimate of that earlier scan (``smoother``'s lag back) through the fixed-lag smoother,
    null until there is one; updated here as the filter is.
    """
    est = item.estimate
    sigma, quality = report_sigma(est, fallback_sigma), reported_quality(est)
    speed, yaw_rate = QUANTITY_FIELDS
    record = {
        "sensor_time": round(item.sensor_time, 6),
        speed: round(est.speed_kmh, 6),
        yaw_rate: round(est.yaw_rate_degs, 6),
        field_name(speed, "sigma"): round(sigma[0], 6) if sigma else None,
        field_name(yaw_rate, "sigma"): round(sigma[1], 6) if sigma else None,
        "sigma_source": sigma[2] if sigma else None,
        "quality": round(quality, 6) if quality is not None else None,
        "valid": bool(est.valid),
        "latency_ms": round(item.latency_s * 1e3, 3),
        "dt": round(est.dt, 6),
        "points": item.points,
    }
    si_sigma = (output_sigma(est, fallback_sigma) or (np.nan, np.nan))[:2]  # unusable: predicted through
    if motion_filter is not None:
        value, _ = motion_filter.update(item.sensor_time, (est.speed, est.yaw_rate), si_sigma)
        record.update(_report_pair(value, "filtered"))
    if smoother is not None:
        back = smoother.update(item.sensor_time, (est.speed, est.yaw_rate), si_sigma)
        record["smoothed_sensor_time"] = round(back[0], 6) if back is not None else None
        record.update(_report_pair(back[1] if back is not None else np.full(2, np.nan), "smoothed"))
    return record


def _report_pair(value_si: np.ndarray, modifier: str) -> dict:
    """``speed_kmh_<modifier>``, ``yaw_rate_degs_<modifier>`` of a (speed, yaw rate) pair in SI; null if not finite."""
    value = np.asarray(value_si, np.float64) * SI_TO_REPORT
    return {
        field_name(name, modifier): round(float(v), 6) if np.isfinite(v) else None
        for name, v in zip(QUANTITY_FIELDS, value)
    }


class LivePipeline:
    """Datagrams in, :class:`LiveEstimate` out (one per complete revolution after the first)."""

    def __init__(
        self,
        predictor: Predictor,
        *,
        sensor: str = "vlp16",
        max_lost_fraction: float = 0.1,
        restart_after_s: float = 1.0,
        cut_angle_deg: float | None = None,
    ) -> None:
        """``cut_angle_deg``: the Velodyne azimuth where revolutions are cut (None: where the stream
        started); the simulator's pcaps need ``lidarodom.sim.pcap.DECODER_CUT_ANGLE_DEG`` (178)."""
        self._vd = require_decoder()
        if sensor not in packet_sensors():
            raise ValueError(f"unknown sensor {sensor!r}; known: {', '.join(packet_sensors())}")
        self.predictor, self.sensor = predictor, sensor
        self.max_lost_fraction = float(max_lost_fraction)
        self.cut_angle_deg = None if cut_angle_deg is None else float(cut_angle_deg) % 360.0
        self.gate = PacketGate(sensor, restart_after_s=restart_after_s)
        self.scan_counters = ScanCounters()
        self.last_points: np.ndarray | None = None  # the latest scan given to the predictor (for a live view)
        self._new_decoder()
        self.predictor.reset()
        self.predictor.warm_up()  # the first scan must not pay for compilation

    @property
    def packet_counters(self) -> PacketCounters:
        return self.gate.counters

    def _new_decoder(self) -> None:
        config = self._vd.Config(model=getattr(self._vd.Model, get_sensor(self.sensor).packets.decoder_model))
        if self.cut_angle_deg is not None:
            config.cut_angle = self.cut_angle_deg
        self._decoder = self._vd.StreamDecoder(config)
        self._scan_packets = 0  # accepted packets of the revolution being assembled
        # With a cut angle the first revolution runs from wherever the stream began to the cut.
        self._next_scan_is_partial = self.cut_angle_deg is not None
        self._scan_lost_at_start = self.gate.counters.lost

    def feed(self, payload: bytes, arrival: float | None = None) -> LiveEstimate | None:
        """One datagram (``arrival``: host time.time() of its reception); an estimate when it completes one."""
        arrival = time.time() if arrival is None else arrival
        lost_before = self.gate.counters.lost
        verdict = self.gate.check(payload)
        if verdict in (Verdict.GARBAGE, Verdict.DUPLICATE, Verdict.REORDERED):
            return None
        if verdict == Verdict.RESTART:
            self._new_decoder()
            self.predictor.reset()
        try:
            result = self._decoder.decode(arrival, payload)
        except Exception as exc:
            self.scan_counters.errors += 1
            log.warning("decoder error: %s", exc)
            self._new_decoder()
            return None
        if result is None:
            self._scan_packets += 1
            return None
        # This packet opened the next revolution: the finished one is everything before it.
        packets, lost = self._scan_packets, lost_before - self._scan_lost_at_start
        self._scan_packets, self._scan_lost_at_start = 1, lost_before
        return self._finish_scan(result, packets, lost, arrival)

    def _finish_scan(self, result, packets: int, lost: int, arrival: float) -> LiveEstimate | None:
        stamps, points = result
        counters = self.scan_counters
        counters.scans += 1
        if self._next_scan_is_partial:
            self._next_scan_is_partial = False
            counters.partial_scans += 1
            return None
        if lost > self.max_lost_fraction * max(packets + lost, 1):
            counters.incomplete_scans += 1
            self.predictor.reset()  # the next pair would span two revolutions
            return None
        if len(points) == 0:
            counters.empty_scans += 1
            self.predictor.reset()
            return None
        try:
            self.last_points = np.ascontiguousarray(points[:, :3])
            estimate = self.predictor.update(self.last_points, float(stamps.device))
        except Exception as exc:
            counters.errors += 1
            log.warning("predictor error: %s", exc)
            self.predictor.reset()
            return None
        if estimate is None:
            counters.sequence_starts += 1
            return None
        counters.estimates += 1
        counters.invalid_estimates += not estimate.valid
        return LiveEstimate(estimate, float(stamps.device), time.time() - arrival, len(points))

    def status(self) -> dict:
        """Every counter, for the status line and the final summary."""
        out = {"packets": self.gate.counters.as_dict(), "scans": asdict(self.scan_counters)}
        out["scans"]["predictor_resets"] = self.predictor.resets
        return out


def run_live(
    pipeline: LivePipeline,
    receiver,
    *,
    emit: Callable[[LiveEstimate], None],
    should_stop: Callable[[], bool],
    poll_s: float = 0.1,
    on_tick: Callable[[], None] | None = None,
    tick_s: float = 1.0,
    max_batch: int = 256,
) -> None:
    """Feed ``receiver``'s datagrams to ``pipeline`` until ``should_stop()``; ``emit`` each estimate.

    Waits at most ``poll_s`` for a datagram and handles at most ``max_batch`` (~3 scans) per
    round, so a stop request is seen within ~0.1 s even in a burst; ``on_tick`` runs every
    ``tick_s`` (the CLI's status line).
    """
    next_tick = time.monotonic() + tick_s
    while not should_stop():
        for payload, arrival in receiver.drain(timeout=poll_s, max_items=max_batch):
            item = pipeline.feed(payload, arrival)
            if item is not None:
                emit(item)
        if on_tick is not None and time.monotonic() >= next_tick:
            next_tick = time.monotonic() + tick_s
            on_tick()
