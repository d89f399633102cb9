"""End to end against the ground truth: simulate, build a store, train, replay the pcap into `lidarodom live`.

A small network is trained for a few seconds on one simulated VLP-16 drive in fp32 (it
memorises that drive; its last epoch's weights are used); its pcap is then replayed over loopback into a `live`
process (the default int8 fast path, as on the vehicle), and the JSON lines are
compared with the simulator's instruments (imu.csv, the true speed and yaw rate
averaged over each scan interval): the whole chain -- packets, stream decoder,
revolution assembly, data image, exported and quantised network, output units
and sensor clock -- must reproduce what the network learned, i.e. be clearly
better than predicting the drive's mean.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from live_helpers import replay_into_live

from lidarodom.labels import mean_over_intervals

pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra (velodyne-decoder)")
pytest.importorskip("onnxruntime", reason="live's default backend needs the 'onnx' extra")
pytest.importorskip("embreex", reason="needs the simulator's ray casting (extra 'sim')")
import lidarodom.sim as sim

pytestmark = pytest.mark.slow

N_FRAMES = 60  # 6 s at 10 Hz
SMALL_NET = {"width": 8, "fc": 32, "dropout": 0.0}
# Predicting the drive's mean gives 1.9 km/h and 11 deg/s RMS (the drive keeps to 15-22 km/h but
# turns at up to 26 deg/s).  The network of the last epoch, fp32, measured through PyTorch over seeds
# 0-5: RMS at most 0.15x the mean's (0.09-0.29 km/h, 0.45-1.4 deg/s).  best.pt is not used: it is
# chosen on a 5-pair validation split and was, for some seeds, an early epoch at 0.7x the mean's
# (a failure first taken for a CPU difference).  The bounds leave 3x room for int8 and
# another machine's rounding.
SPEED_RMS_MAX_KMH, YAW_RMS_MAX_DPS = 1.0, 4.0
BETTER_THAN_MEAN = 0.5  # RMS at most half the mean predictor's


@pytest.fixture(scope="module")
def trained_drive(tmp_path_factory):
    """(checkpoint, pcap, sequence folder) of a network trained on one simulated drive."""
    from lidarodom.data.build import build_store
    from lidarodom.sources import open_source
    from lidarodom.training.config import TrainConfig
    from lidarodom.training.loop import train

    root = tmp_path_factory.mktemp("e2e_truth")
    preset = sim.make_preset("tiny", seed=3)
    drive = preset.drives[0].model_copy(update={"n_frames": N_FRAMES})  # the training drive only
    sim.write_kitti_dataset(sim.Simulation(preset.model_copy(update={"drives": [drive]})), root / "drive", pcap=True)
    build_store(open_source(root / "drive"), root / "store", workers=1)
    config = TrainConfig().with_overrides(
        **{
            "model.kwargs": SMALL_NET,
            "data.batch_size": 16,
            "optim.epochs": 20,
            "optim.lr": 3e-3,
            "data.val_fraction": 0.1,
            "run.threads": 1,
            "run.seed": 0,
            "run.device": "cpu",
            "run.eval_mirror": False,
            "run.precision": "fp32",  # numerics that do not depend on the CPU's bf16
            # the plain loop: the default recipe's augmentations need more than this tiny budget
            "data.rotation_columns": 0,
            "data.stop_prob": 0.0,
            "data.scale_prob": 0.0,
        }
    )
    train(root / "store", root / "run", config)
    seq = root / "drive" / "dataset" / "sequences" / drive.sequence
    return root / "run" / "last.pt", seq / "velodyne.pcap", seq


def _truth(seq) -> tuple[np.ndarray, np.ndarray]:
    """Scan times [s] (N,) and the true (km/h, deg/s) over each (t-1, t] (N-1, 2), from imu.csv."""
    times = np.loadtxt(seq / "times.txt", ndmin=1)
    with open(seq / "imu.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    true = np.array([[float(r["speed_true"]), float(r["yaw_rate_true"])] for r in rows])
    mean = mean_over_intervals(t, true, times)
    return times, np.column_stack([mean[:, 0] * 3.6, np.degrees(mean[:, 1])])


def test_live_estimates_of_a_replayed_drive_match_the_ground_truth(trained_drive, tmp_path):
    from lidarodom.sim.pcap import DECODER_CUT_ANGLE_DEG

    checkpoint, pcap, seq = trained_drive
    lines, summary = replay_into_live(
        checkpoint,
        pcap,
        tmp_path,
        "--cut-angle",
        str(DECODER_CUT_ANGLE_DEG),
        "--no-refine",  # what the network learned, through the live chain (registration: tests/inference)
        rate=3.0,
        in_process=True,
        expect_lines=N_FRAMES - 2,
    )
    assert summary["packets"]["dropped"] == summary["packets"]["lost"] == 0
    assert len(list(checkpoint.parent.glob("last.pt.onnx-int8-*.onnx"))) == 1, "live cached the int8 graph"
    times, truth = _truth(seq)
    # live drops the first revolution (partial after the start) and pairs from the next: frames 2..N-1
    assert len(lines) == N_FRAMES - 2
    got_t = np.array([r["sensor_time"] % 3600 for r in lines])  # packets carry microseconds past the hour
    np.testing.assert_allclose(got_t, times[2:], atol=2e-3)
    got = np.array([[r["speed_kmh"], r["yaw_rate_degs"]] for r in lines])
    want = truth[1:]  # truth[k] is the transition ending at frame k + 1
    rms = np.sqrt(np.mean((got - want) ** 2, axis=0))
    rms_of_mean = want.std(axis=0)  # the best constant prediction
    assert rms[0] < SPEED_RMS_MAX_KMH and rms[1] < YAW_RMS_MAX_DPS, (rms, rms_of_mean)
    assert np.all(rms < BETTER_THAN_MEAN * rms_of_mean), (rms, rms_of_mean)
