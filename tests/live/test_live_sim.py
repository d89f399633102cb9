"""A simulated drive's pcap (lidarodom.sim's VLP-16 encoder) through the live pipeline.

The test network has random weights, so this checks the chain, not the accuracy:
every simulated revolution comes out as one scan at the simulated time, its data
image equals the image of the simulator's own point cloud (up to the packets' 2 mm
and 0.01 degree resolution), and the estimates equal the offline Predictor's.
"""

from __future__ import annotations

import numpy as np
import pytest
from live_helpers import make_predictor

from lidarodom.image import make_image
from lidarodom.live import LivePipeline, read_pcap_udp

pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra (velodyne-decoder)")

pytest.importorskip("embreex", reason="needs the simulator's ray casting (extra 'sim')")
import lidarodom.sim as sim
from lidarodom.sim import pcap as sim_pcap

N_FRAMES = 8


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    simulation = sim.Simulation(sim.make_preset("tiny", seed=3))
    frames = [simulation.render(0, k) for k in range(N_FRAMES)]
    path = tmp_path_factory.mktemp("sim_pcap") / "drive.pcap"
    sim_pcap.write_vlp16_pcap(path, [f.sweep for f in frames])
    return frames, list(read_pcap_udp(path))


def test_simulated_pcap_scans_images_and_estimates(simulated):
    frames, datagrams = simulated
    predictor = make_predictor().use_refinement(False)  # compared below with the image path, which has no scans
    pipe = LivePipeline(predictor, cut_angle_deg=sim_pcap.DECODER_CUT_ANGLE_DEG)
    estimates, images = [], []
    for stamp, payload in datagrams:
        scans_before = pipe.scan_counters.scans
        item = pipe.feed(payload, stamp)
        if pipe.scan_counters.scans > scans_before and predictor.last_image is not None:
            images.append(predictor.last_image.copy())
        if item is not None:
            estimates.append(item)
    status = pipe.status()
    assert status["packets"]["dropped"] == status["packets"]["lost"] == 0
    # the cut lies inside each revolution's last packet, so every revolution comes out at once; the
    # first is dropped as possibly partial (a cut angle is set): frames 1.. are imaged, 2.. paired
    assert status["scans"]["scans"] == N_FRAMES and status["scans"]["partial_scans"] == 1
    assert len(images) == N_FRAMES - 1 and len(estimates) == N_FRAMES - 2
    times = np.array([e.sensor_time for e in estimates]) - sim_pcap.PCAP_EPOCH_S
    np.testing.assert_allclose(times, [f.time_s for f in frames[2:]], atol=2e-3)
    for image, frame in zip(images, frames[1:]):
        reference = make_image(frame.points[:, :3], spec=predictor.spec)
        assert np.mean(np.abs(image - reference) < 2e-3) > 0.97
    offline = make_predictor()
    offline.update_image(
        images[0], estimates[0].sensor_time - estimates[0].estimate.dt
    )  # the same steps: the same period
    for image, est in zip(images[1:], estimates):
        again = offline.update_image(image, est.sensor_time)
        assert (again.speed, again.yaw_rate) == (est.estimate.speed, est.estimate.yaw_rate)
