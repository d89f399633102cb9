"""Velodyne pcap captures (VLP-16, VLP-32, HDL-32E, HDL-64E) via ``velodyne-decoder``.

Packets are cut into revolutions by the decoder (at its ``cut_angle``); each
revolution is one frame with per-point times.  The frame time is the decoder's
scan stamp in the chosen clock (``clock=``): ``host`` (default), the capture time
of the revolution's last packet, i.e. the end of the sweep, in the pcap's
(epoch) seconds; or ``device``, the sensor's own top-of-hour clock.

Ground truth comes from a CSV (``gt=``: t, speed, yaw_rate, units in the header,
times in the same clock as the frames, or shifted into it by ``gt_time_offset_s``:
the simulator's pcap clock is its drive time + ``lidarodom.sim.pcap.PCAP_EPOCH_S``).
``gt="gprmc"`` takes the GNSS fixes of the capture's position packets instead
(``lidarodom.sources.nmea``: coarse, ~1 Hz, yaw rate from the course).
Scans only (``truth=False``): no CSV is opened and no GPRMC sentence is parsed
(``gt=`` and ``gt_time_offset_s=`` are refused); labels are NaN.

The capture must be classic libpcap (not pcapng); a file cut off mid-record is an
error naming the record.  The first and last frames of a capture may be partial
revolutions (the capture starts and stops anywhere).

Random access decodes sequentially: reading frame i after frame i-1 continues the
stream, anything else restarts it; the build reads a pcap in one ordered pass
(``sequential = True``), so sequences, not frames, run in parallel.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from lidarodom.sensors import sensor_of_model
from lidarodom.sources.base import (
    NO_TRUTH,
    Sequence,
    SourceError,
    check_times,
    refuse_truth_options,
    require_extra,
)
from lidarodom.sources.libpcap import check_pcap_header, iter_udp_datagrams
from lidarodom.sources.nmea import GprmcGroundTruth, parse_gprmc
from lidarodom.sources.streams import read_gt_csv

__all__ = ["PcapSequence", "open_pcap"]

log = logging.getLogger(__name__)


def _config(vd, path: Path, model: str | None):
    config = vd.Config()
    if model is None:
        try:  # only the HDL-64E says what it is inside the capture
            config.model, config.calibration = vd.hdl64e.detect_hdl64e(str(path))
        except Exception:
            raise SourceError(
                f"{path}: cannot tell the sensor model from the capture (only an HDL-64E says what it is); "
                "pass --model (VLP16, VLP32C, HDL32E, HDL64E_S2, ...)"
            ) from None
        return config
    try:
        config.model = getattr(vd.Model, model.upper().replace("-", "_"))
    except AttributeError:
        raise SourceError(
            f"--model: unknown Velodyne model {model!r}; known: {', '.join(vd.Model.__members__)}"
        ) from None
    return config


def _iter_revolutions(path: Path, config, fixes: list | None = None) -> Iterator[tuple]:
    """Yield (TimePair, points (N, 8)) per revolution; SourceError naming the record on corruption.

    GPRMC fixes found in position packets are appended to ``fixes`` when given.
    """
    vd = require_extra("velodyne_decoder", "pcap")
    decoder = vd.StreamDecoder(config)
    k = -1
    try:
        for k, host_stamp, data in iter_udp_datagrams(path):  # noqa: B007 - k names the record on errors
            if len(data) != vd.PACKET_SIZE:
                if fixes is not None:
                    _collect_gprmc(data, fixes)
                continue  # position / telemetry packets and foreign traffic
            result = decoder.decode(host_stamp, data)
            if result is not None:
                yield result
        result = decoder.finish()
    except SourceError:
        raise
    except Exception as exc:  # the decoder raises its own types on corrupt data
        raise SourceError(f"{path}: record {k}: undecodable packet ({type(exc).__name__}: {exc})") from None
    if result is not None:
        yield result


def _collect_gprmc(payload: bytes, fixes: list) -> None:
    for tag in (b"$GPRMC", b"$GNRMC"):
        at = payload.find(tag)
        if at >= 0:
            end = payload.find(b"\n", at)
            fix = parse_gprmc(payload[at : end if end > 0 else len(payload)].decode("ascii", "replace"))
            if fix is not None:
                fixes.append(fix)
            return


class PcapSequence(Sequence):
    """All revolutions of one pcap capture."""

    format = "pcap"
    sequential = True

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        gt: str | os.PathLike | None = None,
        model: str | None = None,
        clock: str = "host",
        gt_time_offset_s: float = 0.0,
        truth: bool = True,
    ) -> None:
        """``truth=False``: scans only, neither a CSV nor the position packets' GPRMC are read."""
        super().__init__()
        self.path = Path(path)
        self.truth = truth
        refuse_truth_options(truth, where=self.path, gt=(gt, None), gt_time_offset_s=(gt_time_offset_s, 0.0))
        vd = require_extra("velodyne_decoder", "pcap")
        self.name = self.path.stem
        if not self.path.is_file():
            raise SourceError(f"{self.path}: no such capture")
        if clock not in ("host", "device"):
            raise SourceError(f"{self.path}: clock must be host or device, not {clock!r}")
        self.model, self.clock = model, clock
        check_pcap_header(self.path)  # "not a pcap" before "cannot tell the sensor model"
        self._config = _config(vd, self.path, model)
        self.sensor = sensor_of_model(model or str(self._config.model).rsplit(".", 1)[-1])
        fixes: list | None = [] if truth else None  # scans only: the GNSS sentences are ground truth too
        stamps = [getattr(stamp, clock) for stamp, _ in _iter_revolutions(self.path, self._config, fixes)]
        if not stamps:
            raise SourceError(f"{self.path}: no Velodyne data packets (port 2368, 1206-byte payloads)")
        self.frame_numbers = np.arange(len(stamps), dtype=np.int64)
        self.times = check_times(np.array(stamps), where=f"{self.path} (scan stamps)")
        self.gt_path, self.stream, self.gt_time_offset_s = None, None, 0.0
        self._cursor = None
        if truth:
            self._load_truth(gt, float(gt_time_offset_s), fixes)

    def _load_truth(self, gt: str | os.PathLike | None, gt_time_offset_s: float, fixes: list) -> None:
        if gt is None:
            raise SourceError(
                f"{self.path}: no ground truth; pass --gt CSV (t, speed, yaw_rate) or --gt gprmc (the GNSS fixes)"
            )
        self.gt_path = Path(gt)
        self.gt_time_offset_s = gt_time_offset_s
        if str(gt) == "gprmc":
            self.stream = GprmcGroundTruth(fixes, where=self.path)
        else:
            stream = read_gt_csv(self.gt_path, source="csv")
            self.stream = dataclasses.replace(stream, t=stream.t + self.gt_time_offset_s)

    def __getstate__(self) -> dict:  # the decoder stream does not cross processes
        state = {**self.__dict__, "_cursor": None}
        state.pop("_config")
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._config = _config(require_extra("velodyne_decoder", "pcap"), self.path, self.model)

    def read_points(self, i: int) -> np.ndarray:
        if self._cursor is None or self._cursor[0] > i:
            self._cursor = (0, _iter_revolutions(self.path, self._config))
        pos, it = self._cursor
        for _ in range(i - pos):
            next(it, None)
        item = next(it, None)
        self._cursor = (i + 1, it)
        if item is None:
            raise SourceError(f"{self.describe(i)}: the capture ended early (read it again?)")
        return np.ascontiguousarray(item[1][:, :4], dtype=np.float32)

    def key_options(self) -> dict:
        if not self.truth:
            return {"model": self.model, "clock": self.clock, "labels": NO_TRUTH}
        gt = "gprmc" if str(self.gt_path) == "gprmc" else str(self.gt_path.resolve())
        return {"model": self.model, "clock": self.clock, "gt": gt, "gt_time_offset_s": self.gt_time_offset_s}

    def tags(self) -> dict:
        if not self.truth:
            return super().tags()
        return {**super().tags(), "label_source_file": str(self.gt_path)}


def open_pcap(path: str | os.PathLike, *, truth: bool = True, **opts) -> list[PcapSequence]:
    """One capture file, or every ``*.pcap`` in a folder (the same options for each; ``truth=False``: scans only)."""
    root = Path(path)
    files = sorted(root.glob("*.pcap")) if root.is_dir() else [root]
    if not files:
        raise SourceError(f"{root}: no .pcap files")
    return [PcapSequence(f, truth=truth, **opts) for f in files]
