"""The build summary and the store info as plain rows: known answers."""

from __future__ import annotations

from collections import Counter

from lidarodom.data.build import SequenceReport, report_table
from lidarodom.data.store_summary import info_table, ranges_line


def test_the_build_table_has_one_row_per_sequence() -> None:
    built = SequenceReport("00", "src", frames=10, stored=9, pairs=8, skipped=Counter(empty=1), label_source="poses")
    kept = SequenceReport("01", "src", status="already in store", frames=5)
    table = report_table([built, kept])
    assert table["headers"][:3] == ("seq", "status", "frames") and "no GT" in table["right"]
    assert table["rows"] == [
        ("00", "built", "10", "9", "8", "1 empty", "0", "0", "poses"),
        ("01", "already in store", "5", "-", "-", "-", "0", "0", "-"),
    ]


def test_the_info_table_and_the_ranges_line() -> None:
    seq = {"name": "00", "role": None, "sensor": "vlp16", "frames": 3, "pairs": 2, "duration_s": 0.2,
           "distance_m": 1.25, "label_source": "poses", "areas": {"A": 3}}  # fmt: skip
    info = {
        "path": "s.store", "version": 1, "image_dtype": "float16", "spec": {"name": "paper"}, "sequences": [seq],
        "frames": 3, "pairs": 2, "duration_s": 0.2, "distance_m": 1.25, "size_bytes": 2_500_000,
        "label_ranges": {"speed_mps": [0.0, 10.0], "yaw_rate_rads": [-0.1, 0.1]},
    }  # fmt: skip
    table = info_table(info)
    assert table["title"] == "s.store  (store v1, float16 images, spec paper)"
    assert table["rows"] == [("00", "-", "vlp16", "3", "2", "0.2", "1.2", "poses", "A:3")]
    assert table["total"] == ("total", "", "", "3", "2", "0.2", "1.2", "", "")
    assert ranges_line(info) == "speed 0.00 … 36.00 km/h · yaw rate -5.73 … 5.73 deg/s · 2.5 MB on disk"
    assert ranges_line({**info, "label_ranges": {}}) is None
