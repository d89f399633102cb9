"""LivePipeline robustness: loss, reordering, duplicates, garbage, restarts, the hour mark; never raises."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from live_helpers import feed_all, make_predictor, motion
from vlp16_packets import drive_packets

from lidarodom.inference.estimate import RENAMED_FIELDS
from lidarodom.live import LivePipeline, estimate_record

pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra (velodyne-decoder)")


@pytest.fixture
def pipeline(predictor):
    return LivePipeline(predictor)


@pytest.fixture(scope="module")
def shared_predictor():
    return make_predictor()


@pytest.fixture(scope="module")
def clean(drive):
    """Estimates and counters of the clean drive (the reference for the faulty ones)."""
    pipe = LivePipeline(make_predictor())
    return motion(feed_all(pipe, drive)), pipe.status()


def test_clean_stream_gives_one_estimate_per_revolution_after_the_first(clean, drive):
    est, status = clean
    assert status["scans"]["scans"] == 6  # 6.2 revolutions: the 7th is still open
    assert len(est) == 5 and status["scans"]["sequence_starts"] == 1
    assert np.allclose(np.diff(est[:, 0]), 0.1, atol=0.002)  # sensor clock, 10 Hz
    p = status["packets"]
    assert p["received"] == p["accepted"] == len(drive) and p["dropped"] == p["lost"] == p["restarts"] == 0
    assert np.isfinite(est).all()


def test_json_record_has_the_cli_units(pipeline, drive):
    item = feed_all(pipeline, drive)[0]
    rec = estimate_record(item)
    assert set(rec) >= {"sensor_time", "speed_kmh", "yaw_rate_degs", "latency_ms"}
    assert not set(rec) & set(RENAMED_FIELDS)  # docs/conventions.md's names only, never the old ones
    assert rec["speed_kmh"] == pytest.approx(item.estimate.speed * 3.6, abs=1e-6)
    assert rec["yaw_rate_degs"] == pytest.approx(np.degrees(item.estimate.yaw_rate), abs=1e-6)
    assert rec["speed_kmh_sigma"] is rec["yaw_rate_degs_sigma"] is rec["sigma_source"] is None  # none known
    # quality as the predictor gives it (None until it does); valid consistent with it
    assert rec["quality"] is None or 0.0 <= rec["quality"] <= 1.0
    assert rec["valid"] is (rec["quality"] is None or rec["quality"] >= 0.5) is item.estimate.valid


def test_the_counters_count_the_invalid_estimates(clean):
    est, status = clean
    assert 0 <= status["scans"]["invalid_estimates"] <= status["scans"]["estimates"] == len(est)


def test_json_record_carries_a_sigma(pipeline, drive):
    from dataclasses import replace

    from lidarodom.inference.uncertainty import ModelSigma

    item = feed_all(pipeline, drive)[0]
    fallback = ModelSigma(1.0, 0.1, "validation_rms")
    rec = estimate_record(item, fallback)
    assert rec["speed_kmh_sigma"] == pytest.approx(3.6) and rec["sigma_source"] == "validation_rms"
    own = replace(item, estimate=replace(item.estimate, speed_sigma=0.5, yaw_rate_sigma=0.02))
    rec = estimate_record(own, fallback)  # the model's own sigma wins over the fallback
    assert rec["speed_kmh_sigma"] == pytest.approx(1.8) and rec["yaw_rate_degs_sigma"] == pytest.approx(
        np.degrees(0.02), abs=1e-6
    )
    assert rec["sigma_source"] == "model"


def _weights(items, fallback) -> np.ndarray:
    """(n, 2) the sigmas predict --filter weighs the estimates by: the fallback's, or the estimate's own,
    inflated for an estimate that is not valid."""
    from lidarodom.inference.uncertainty import output_sigma

    return np.array([output_sigma(item.estimate, fallback)[:2] for item in items])


def test_json_record_with_a_filter_carries_the_causal_estimates_in_order(pipeline, drive):
    from lidarodom.inference.motion_filter import MotionFilter, filter_estimates
    from lidarodom.inference.uncertainty import ModelSigma

    items = feed_all(pipeline, drive)
    fallback = ModelSigma(1.0, 0.1, "validation_rms")
    motion_filter = MotionFilter()
    records = [estimate_record(item, fallback, motion_filter) for item in items]
    t = np.array([item.sensor_time for item in items])
    raw = np.array([(item.estimate.speed, item.estimate.yaw_rate) for item in items])
    offline = filter_estimates(t, raw, _weights(items, fallback))  # what predict --filter computes
    live = np.array([(r["speed_kmh_filtered"], r["yaw_rate_degs_filtered"]) for r in records])
    np.testing.assert_allclose(live, offline * [3.6, np.degrees(1.0)], atol=1e-5)
    assert "speed_kmh_filtered" not in estimate_record(items[0], fallback)  # without a filter: the plain line


def test_json_record_with_a_smoother_carries_the_scan_lag_back_smoothed(pipeline, drive):
    from lidarodom.inference.motion_smoother import FixedLagSmoother, SmootherConfig, smooth_estimates
    from lidarodom.inference.uncertainty import ModelSigma

    items = feed_all(pipeline, drive)
    fallback = ModelSigma(1.0, 0.1, "validation_rms")
    smoother = FixedLagSmoother(1)
    records = [estimate_record(item, fallback, smoother=smoother) for item in items]
    assert records[0]["smoothed_sensor_time"] is None and records[0]["speed_kmh_smoothed"] is None
    t = np.array([item.sensor_time for item in items])
    raw = np.array([(item.estimate.speed, item.estimate.yaw_rate) for item in items])
    offline = smooth_estimates(t, raw, _weights(items, fallback), config=SmootherConfig(max_lag_scans=1))
    assert [r["smoothed_sensor_time"] for r in records[1:]] == pytest.approx(t[:-1].tolist(), abs=1e-6)
    live = np.array([(r["speed_kmh_smoothed"], r["yaw_rate_degs_smoothed"]) for r in records[1:]])
    np.testing.assert_allclose(live, offline[:-1] * [3.6, np.degrees(1.0)], atol=1e-5)
    assert "speed_kmh_smoothed" not in estimate_record(items[0], fallback)  # without a smoother: the plain line
    assert not set(records[-1]) & set(RENAMED_FIELDS)


def test_duplicates_are_dropped_and_change_nothing(pipeline, drive, clean):
    faulty = []
    for i, d in enumerate(drive):
        faulty += [d, d] if i % 7 == 0 else [d]
    est = motion(feed_all(pipeline, faulty))
    assert pipeline.status()["packets"]["duplicate"] == len(faulty) - len(drive)
    np.testing.assert_array_equal(est, clean[0])


def test_garbage_is_counted_by_reason_and_changes_nothing(pipeline, drive, clean):
    rng = np.random.default_rng(1)
    good = drive[10][1]
    bad_flag = b"\x00\x00" + good[2:]
    bad_azimuth = good[:2] + struct.pack("<H", 36000) + good[4:]
    bad_factory = good[:-1] + b"\x99"
    bad_stamp = good[:1200] + struct.pack("<I", 3_600_000_000) + good[1204:]
    junk = [
        b"",
        b"x",
        rng.bytes(1206),
        rng.bytes(512),
        good[:600],
        good + b"\x00",
        bad_flag,
        bad_azimuth,
        bad_factory,
        bad_stamp,
    ]
    faulty = []
    for i, d in enumerate(drive):
        faulty.append(d)
        if i % 11 == 0:
            faulty.append((d[0], junk[(i // 11) % len(junk)]))
    est = motion(feed_all(pipeline, faulty))
    p = pipeline.status()["packets"]
    assert p["garbage"] == len(faulty) - len(drive)
    assert set(p["garbage_reasons"]) <= {"size", "block_flag", "azimuth", "timestamp", "factory_bytes"}
    assert p["garbage_reasons"]["size"] >= 4
    np.testing.assert_array_equal(est, clean[0])


def test_reordered_packets_are_dropped_not_allowed_to_cut_a_revolution(pipeline, drive, clean):
    faulty = list(drive)
    swaps = list(range(20, len(faulty) - 1, 37))
    for i in swaps:
        faulty[i], faulty[i + 1] = faulty[i + 1], faulty[i]
    est = motion(feed_all(pipeline, faulty))
    status = pipeline.status()
    assert status["packets"]["reordered"] == len(swaps)
    assert status["scans"]["scans"] == clean[1]["scans"]["scans"]  # no extra, premature revolutions
    assert len(est) == len(clean[0])
    np.testing.assert_allclose(est[:, 0], clean[0][:, 0])


def test_random_packet_loss_is_estimated_and_survived(pipeline, drive):
    rng = np.random.default_rng(2)
    keep = rng.random(len(drive)) > 0.03
    keep[:2] = True
    est = motion(feed_all(pipeline, [d for d, k in zip(drive, keep) if k]))
    status = pipeline.status()
    assert status["packets"]["lost"] == int((~keep).sum())  # isolated losses are counted exactly
    assert len(est) >= 3 and np.isfinite(est).all()


def test_a_revolution_with_heavy_loss_is_dropped_and_pairing_restarts(pipeline, drive):
    faulty = [d for i, d in enumerate(drive) if not (200 <= i < 225)]  # a third of the 3rd revolution
    est = motion(feed_all(pipeline, faulty))
    status = pipeline.status()["scans"]
    assert status["incomplete_scans"] == 1
    assert len(est) >= 2 and np.all(np.diff(est[:, 0]) < 0.35)
    assert status["sequence_starts"] == 2  # the first scan, then the scan after the dropped one


def test_sensor_restart_starts_a_new_sequence(pipeline):
    before = drive_packets(3.2, t0_s=900.0, az0_deg=40.0)
    after = drive_packets(3.2, t0_s=12.0, az0_deg=250.0)  # clock and azimuth jump back
    est = feed_all(pipeline, before + after)
    status = pipeline.status()
    assert status["packets"]["restarts"] == 1
    assert status["scans"]["sequence_starts"] == 2
    assert all(0.09 < e.estimate.dt < 0.11 for e in est)  # no pair spans the restart
    times = np.array([e.sensor_time for e in est])
    assert (times < 100).sum() >= 1 and (times > 900).sum() >= 1


def test_the_hour_mark_is_not_a_restart(pipeline):
    est = feed_all(pipeline, drive_packets(5.2, t0_s=3599.75))  # the packet clock wraps to 0
    status = pipeline.status()
    assert status["packets"]["restarts"] == 0 and status["packets"]["reordered"] == 0
    assert len(est) == 4 and all(0.09 < e.estimate.dt < 0.11 for e in est)


def test_a_decoder_error_is_counted_not_raised(pipeline, drive):
    feed_all(pipeline, drive[:10])

    def broken(*_):
        raise RuntimeError("corrupt")

    pipeline._decoder = type("Broken", (), {"decode": staticmethod(broken)})()
    assert pipeline.feed(drive[10][1], drive[10][0]) is None
    assert pipeline.status()["scans"]["errors"] == 1
    assert len(feed_all(pipeline, drive[11:])) >= 3  # a fresh decoder carries on


def test_a_non_finite_estimate_is_counted_never_emitted(pipeline, drive, clean, caplog):
    real, calls = pipeline.predictor._run, []

    def second_pair_nan(x):
        calls.append(1)
        return real(x) * (np.nan if len(calls) == 2 else 1.0)

    pipeline.predictor._run = second_pair_nan
    est = motion(feed_all(pipeline, drive))
    assert np.isfinite(est).all() and pipeline.status()["scans"]["errors"] == 1
    assert len(est) == len(clean[0]) - 2  # the NaN pair, and the next (its predecessor was forgotten)
    assert "not finite" in caplog.text


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(st.binary(max_size=1300), st.integers(0, 400)), max_size=40))
@pytest.mark.slow
def test_any_datagram_sequence_never_raises(drive, shared_predictor, data):
    pipe = LivePipeline(shared_predictor)
    for item in data:
        payload = drive[item][1] if isinstance(item, int) else item
        pipe.feed(payload, 100.0)
    p = pipe.status()["packets"]
    assert p["received"] == len(data) == p["accepted"] + p["dropped"]


def test_a_cut_angle_drops_the_partial_first_revolution(predictor, drive):
    pipe = LivePipeline(predictor, cut_angle_deg=178.0)
    est = feed_all(pipe, drive)  # the drive starts at azimuth 123.4: 55 degrees to the first cut
    status = pipe.status()["scans"]
    assert status["partial_scans"] == 1 and status["scans"] == 7
    assert len(est) == 5 and all(0.09 < e.estimate.dt < 0.11 for e in est)
