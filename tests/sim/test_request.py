"""`SimRequest`: every refusal of `lidarodom simulate` before the planning, without the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from lidarodom.sim.request import SimRequest, check_request


@pytest.mark.parametrize(
    "request_, message",
    [
        (SimRequest(), "exactly one of --out"),
        (SimRequest(out=Path("a"), store=Path("b")), "exactly one of --out"),
        (SimRequest(store=Path("s"), pcap=True), "it needs --out"),
        (SimRequest(store=Path("s"), force=True), "--force applies to --out only"),
        (SimRequest(preset="tiny", out=Path("o"), pcap=True, sensor="hdl64e"), "use --sensor vlp16"),
        (SimRequest(preset="tiny", store=Path("s"), image_dtype="int4"), "--image-dtype int4: unknown"),
        (SimRequest(preset="tiny", store=Path("s"), spec="nope"), "--spec: "),
    ],
)
def test_what_cannot_go_together_is_refused_before_the_planning(tmp_path, monkeypatch, request_, message) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=message):
        check_request(request_)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_a_request_gives_the_configuration_and_the_stores_image_spec(tmp_path: Path) -> None:
    config, spec = check_request(SimRequest(preset="tiny", seed=3, out=tmp_path / "sim", no_distortion=True))
    assert spec is None and config.lidar.motion_distortion is False
    config, spec = check_request(SimRequest(preset="tiny", store=tmp_path / "st", spec="paper"))
    assert spec.name == "paper" and config.drives
