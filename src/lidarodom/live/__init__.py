"""Live Velodyne input: UDP receiver, packet gate, revolution assembly, pcap replay.

    from lidarodom.inference.predictor import Predictor
    from lidarodom.live import LivePipeline, UdpReceiver, run_live

    pipeline = LivePipeline(Predictor.load("model.int8.onnx"), sensor="vlp16")
    with UdpReceiver("0.0.0.0", 2368) as rx:
        run_live(pipeline, rx, emit=print, should_stop=lambda: False)

Decoding needs the ``pcap`` extra (velodyne-decoder).  See ``docs/realtime.md``.
"""

from lidarodom.live.packets import (
    PACKET_BYTES,
    PacketCounters,
    PacketGate,
    Verdict,
)
from lidarodom.live.pipeline import (
    LiveEstimate,
    LivePipeline,
    ScanCounters,
    estimate_record,
    run_live,
)
from lidarodom.live.receiver import DEFAULT_PORT, UdpReceiver
from lidarodom.live.replay import (
    PcapError,
    ReplayStats,
    load_datagrams,
    read_pcap_udp,
    replay_datagrams,
)

__all__ = [
    "DEFAULT_PORT",
    "PACKET_BYTES",
    "LiveEstimate",
    "LivePipeline",
    "PacketCounters",
    "PacketGate",
    "PcapError",
    "ReplayStats",
    "ScanCounters",
    "UdpReceiver",
    "Verdict",
    "estimate_record",
    "load_datagrams",
    "read_pcap_udp",
    "replay_datagrams",
    "run_live",
]
