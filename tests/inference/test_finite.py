"""Finite estimates or a refusal: the probe at load, the check of every batch, the pair named."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from _synthetic import write_kitti_sequence
from lidarodom.export import synthetic_scan
from lidarodom.image import PAPER_SPEC
from lidarodom.inference.finite import NonFiniteEstimateError, probe_pair
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.recording import predict_recording
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

MEAN, STD = [8.0, 0.0], [4.0, 0.2]
KWARGS = {"width": 8, "fc": 16, "input_shape": [2, 8, 300]}


def _checkpoint(path, *, overflow: tuple[float, float] | None = None):
    """A small checkpoint; ``overflow``: finite weights whose products overflow float32 to these signs' infinities
    (a NaN where the two signs differ and meet).  load_checkpoint refuses NaN/inf weights themselves."""
    torch.manual_seed(0)
    state = create_model("odonet", **KWARGS).state_dict()
    if overflow is not None:
        state["head.2.bias"] = torch.full_like(state["head.2.bias"], 1e38)
        weight = torch.full_like(state["head.5.weight"], 1e38)
        weight[:, ::2] *= torch.tensor(overflow)[:, None]
        state["head.5.weight"] = weight
    return save_checkpoint(Checkpoint("odonet", KWARGS, PAPER_SPEC.model_dump(mode="json"), MEAN, STD, state), path)


def _runner_going_bad(after: int, value: float = np.nan):
    """A runner with finite outputs for its first ``after`` calls, then ``value`` in the second pair's yaw rate."""
    calls = []

    def run(x):
        calls.append(1)
        out = np.zeros((len(x), 2), np.float32)
        if len(calls) > after:
            out[min(1, len(x) - 1), 1] = value
        return out

    return run


def _predictor(runner, **kw):
    return Predictor(spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, runner=runner, source="my.pt", **kw)


@pytest.mark.parametrize("overflow", [(1.0, 1.0), (-1.0, -1.0), (-1.0, 1.0)])
def test_a_model_whose_estimate_overflows_is_refused_at_load_naming_the_file(tmp_path, overflow):
    path = _checkpoint(tmp_path / "bad.pt", overflow=overflow)
    with pytest.raises(NonFiniteEstimateError, match="bad.pt: the model's estimate is not finite") as info:
        Predictor.from_checkpoint(path)
    assert isinstance(info.value, ValueError) and "when it is loaded" in str(info.value)
    assert "np.float" not in str(info.value)


def test_a_finite_checkpoint_loads(tmp_path):
    assert Predictor.from_checkpoint(_checkpoint(tmp_path / "good.pt")).source.endswith("good.pt")


def test_a_cached_onnx_graph_of_a_broken_checkpoint_names_the_checkpoint(tmp_path):
    pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra")
    path = _checkpoint(tmp_path / "bad.pt", overflow=(-1.0, -1.0))
    with pytest.raises(NonFiniteEstimateError, match="bad.pt: "):
        Predictor.load(path, backend="onnx", cache=True)


def test_an_update_that_goes_non_finite_raises_naming_the_scan_time():
    p = _predictor(_runner_going_bad(after=1, value=-np.inf))
    scan = synthetic_scan(np.random.default_rng(0))
    assert p.update(scan, 1.0) is None
    assert p.update(scan, 1.1) is not None  # the first pair is fine
    with pytest.raises(NonFiniteEstimateError, match=r"my.pt: .* on the scan at t=1\.200000 s"):
        p.update(scan, 1.2)


def test_a_speed_of_minus_inf_is_refused_not_clamped_to_zero():
    p = _predictor(lambda x: np.full((len(x), 2), -np.inf, np.float32))
    with pytest.raises(NonFiniteEstimateError, match="speed -inf"):
        p.predict_batch(probe_pair(PAPER_SPEC))


def test_a_batch_names_its_pair_and_the_mirror_is_checked_too():
    pairs = np.repeat(probe_pair(PAPER_SPEC), 3, axis=0)
    with pytest.raises(NonFiniteEstimateError, match="on pair 1 of the batch"):
        _predictor(_runner_going_bad(after=0)).predict_batch(pairs)
    with pytest.raises(NonFiniteEstimateError, match="the mirror image of pair 1"):
        _predictor(_runner_going_bad(after=1), mirror=True).predict_batch(pairs)


def test_predict_dataset_names_the_sequence_and_frame(tmp_path):
    from _synthetic_store import make_synthetic_store
    from lidarodom.data.dataset import PairDataset

    dataset = PairDataset(make_synthetic_store(tmp_path / "store", n_train=12, n_test=6))
    with pytest.raises(NonFiniteEstimateError, match=r"on sequence \S+, frame \d+"):
        _predictor(_runner_going_bad(after=0)).predict_dataset(dataset, batch_size=4)


def test_predict_recording_stops_naming_the_sequence_and_frame(tmp_path):
    write_kitti_sequence(tmp_path, "00", n=6)
    p = _predictor(_runner_going_bad(after=2))  # estimates of frames 1 and 2, then NaN
    with pytest.raises(NonFiniteEstimateError, match="on sequence 00, frame 3"):
        predict_recording(tmp_path, p, check_rows=False)


def test_the_probe_is_the_warm_up_pair():
    image = probe_pair(PAPER_SPEC)
    assert image.shape == (1, 2, *PAPER_SPEC.shape) and image.dtype == np.float32
    assert (image[0, 0] == image[0, 1]).all() and (image < 1.0).any()  # the same street, seen
