"""Predictor: streaming update, gaps and resets, batch API, checkpoint and ONNX loading."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

from lidarodom.export import synthetic_scan
from lidarodom.image import PAPER_SPEC, make_image, make_pair
from lidarodom.inference.predictor import Estimate, Predictor
from lidarodom.models import create_model

MEAN, STD = [8.0, 0.01], [4.0, 0.2]


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return create_model("paper").eval()


@pytest.fixture(scope="module")
def scans():
    return [synthetic_scan(np.random.default_rng(7), shift_m=0.8 * k) for k in range(5)]


def test_first_scan_gives_none_then_one_estimate_per_scan(model, scans):
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    assert p.update(scans[0], 10.0) is None
    est = [p.update(s, 10.0 + 0.1 * k) for k, s in enumerate(scans[1:], 1)]
    assert all(isinstance(e, Estimate) for e in est)
    assert [e.stamp for e in est] == pytest.approx([10.1, 10.2, 10.3, 10.4])
    assert all(e.dt == pytest.approx(0.1) and e.latency_s > 0 for e in est)
    assert est[0].speed_kmh == pytest.approx(est[0].speed * 3.6)
    assert est[0].yaw_rate_degs == pytest.approx(np.degrees(est[0].yaw_rate))


def test_update_equals_the_batch_api_on_the_same_pairs(model, scans):
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    stream = [e for e in p.predict_scans(scans, [0.1 * k for k in range(5)]) if e is not None]
    images = [make_image(s, spec=PAPER_SPEC) for s in scans]
    pairs = np.stack([make_pair(images[k], images[k - 1]) for k in range(1, 5)])
    batch = p.predict_batch(pairs)
    np.testing.assert_allclose([[e.speed, e.yaw_rate] for e in stream], batch, rtol=1e-6, atol=1e-9)
    with torch.inference_mode():
        raw = model(torch.from_numpy(pairs)).numpy()
    np.testing.assert_allclose(batch, raw * np.array(STD) + np.array(MEAN), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("hz", [5.0, 20.0])
def test_one_model_serves_every_scan_rate(model, scans, hz):
    """The same scans at another rate: the same motion per scan, so speed and yaw rate times 10 Hz / rate."""
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    at_10 = [e for e in p.predict_scans(scans, [0.1 * k for k in range(5)]) if e is not None]
    at_hz = [e for e in p.predict_scans(scans, [k / hz for k in range(5)]) if e is not None]
    assert len(at_hz) == 4 and p.resets == 0
    np.testing.assert_allclose(
        [[e.speed, e.yaw_rate] for e in at_hz], [[e.speed * hz / 10, e.yaw_rate * hz / 10] for e in at_10], rtol=1e-6
    )
    images = [make_image(s, spec=PAPER_SPEC) for s in scans]
    pairs = np.stack([make_pair(images[k], images[k - 1]) for k in range(1, 5)])
    np.testing.assert_allclose(
        p.predict_batch(pairs, period_s=1 / hz), [[e.speed, e.yaw_rate] for e in at_hz], rtol=1e-6
    )


def test_each_scan_is_imaged_once(model, scans, monkeypatch):
    from lidarodom.inference import predictor as infer

    calls = []
    real = infer.make_image
    monkeypatch.setattr(infer, "make_image", lambda pts, spec: calls.append(1) or real(pts, spec=spec))
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    p.predict_scans(scans, [0.1 * k for k in range(5)])
    assert len(calls) == len(scans)


@pytest.mark.parametrize("stamps", [[0.0, 0.1, 0.4, 0.5], [0.0, 0.1, 0.05, 0.15], [0.0, 0.1, 0.1, 0.2]])
def test_a_gap_or_a_step_back_starts_over(model, scans, stamps):
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    out = [p.update(s, t) for s, t in zip(scans, stamps)]
    assert out[0] is None and out[1] is not None and out[2] is None and out[3] is not None
    assert p.resets == 1


def test_bad_inputs_raise_clearly(model):
    with pytest.raises(ValueError, match="backend"):
        Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, backend="tensorrt")
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    with pytest.raises(ValueError, match="pairs"):
        p.predict_batch(np.zeros((1, 2, 16, 300), np.float32))
    with pytest.raises(ValueError):
        p.update(np.zeros((10, 2)), 0.0)


def test_from_checkpoint_rebuilds_model_spec_and_normalisation(model, scans, tmp_path):
    from lidarodom.models import checkpoint as ckpt_mod

    ckpt = ckpt_mod.Checkpoint(
        model_name="paper",
        model_kwargs={},
        spec=PAPER_SPEC.model_dump(mode="json"),
        target_mean=MEAN,
        target_std=STD,
        model_state=model.state_dict(),
    )
    path = ckpt_mod.save_checkpoint(ckpt, tmp_path / "model.pt")
    direct = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    loaded = Predictor.from_checkpoint(path)
    assert loaded.spec == PAPER_SPEC
    a = [e for e in direct.predict_scans(scans, [0.1 * k for k in range(5)]) if e]
    b = [e for e in loaded.predict_scans(scans, [0.1 * k for k in range(5)]) if e]
    assert [(e.speed, e.yaw_rate) for e in a] == [(e.speed, e.yaw_rate) for e in b]


def test_onnx_backend_and_file_match_torch(model, scans, tmp_path):
    pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra")
    from lidarodom.export import export_onnx

    stamps = [0.1 * k for k in range(5)]
    ref = np.array(
        [
            [e.speed, e.yaw_rate]
            for e in Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD).predict_scans(scans, stamps)
            if e
        ]
    )
    on_the_fly = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, backend="onnx")
    export_onnx(model, tmp_path / "m.onnx", spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    from_file = Predictor.load(tmp_path / "m.onnx")
    assert from_file.backend == "onnx" and from_file.spec == PAPER_SPEC
    for p in (on_the_fly, from_file):
        got = np.array([[e.speed, e.yaw_rate] for e in p.predict_scans(scans, stamps) if e])
        np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-6)


def test_warm_up_leaves_the_stream_state_alone(model, scans):
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    assert p.update(scans[0], 0.0) is None
    p.warm_up()
    est = p.update(scans[1], 0.1)
    assert est is not None and p.scans == 2


# -- the offline API of the same class (it replaced lidarodom.inference.Predictor) ---------------
def test_mirror_averaging_is_symmetric_on_batches_and_streams(model, scans):
    images = [make_image(s, spec=PAPER_SPEC) for s in scans]
    pairs = np.stack([make_pair(images[k], images[k - 1]) for k in range(1, 5)])
    plain = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    mirrored = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, mirror=True)
    a, b = mirrored.predict_batch(pairs), mirrored.predict_batch(pairs[..., ::-1])
    np.testing.assert_allclose(a[:, 0], b[:, 0], rtol=1e-6)
    np.testing.assert_allclose(a[:, 1], -b[:, 1], rtol=1e-5, atol=1e-9)
    expected = 0.5 * (plain.predict_batch(pairs) + plain.predict_batch(pairs[..., ::-1]) * [1.0, -1.0])
    np.testing.assert_allclose(a, expected, rtol=1e-6, atol=1e-9)
    assert not np.allclose(a, plain.predict_batch(pairs), rtol=1e-3), "an untrained net is not symmetric"
    stream = [e for e in mirrored.predict_scans(scans, [0.1 * k for k in range(5)]) if e]
    np.testing.assert_allclose([[e.speed, e.yaw_rate] for e in stream], a, rtol=1e-6, atol=1e-9)


def test_a_model_in_training_mode_predicts_in_eval_mode_and_is_put_back():
    torch.manual_seed(1)
    net = create_model("odonet", width=8, fc=16, dropout=0.5)  # dropout and batch norm: mode matters
    net.train()
    x = torch.rand(4, 2, 8, 300)
    p = Predictor(net, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    first, second = p.predict_batch(x), p.predict_batch(x)
    assert net.training, "the trainer's module goes on training"
    np.testing.assert_array_equal(first, second)  # no dropout at inference
    with torch.inference_mode():
        raw = net.eval()(x).numpy()
    np.testing.assert_allclose(first, raw * np.array(STD) + np.array(MEAN), rtol=1e-5, atol=1e-7)


def test_predict_dataset_follows_the_dataset_and_checks_its_spec(tmp_path):
    from _synthetic_store import make_synthetic_store
    from lidarodom.data.dataset import PairDataset, SpecMismatchError
    from lidarodom.image import get_spec
    from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

    torch.manual_seed(2)
    kwargs = {"width": 8, "fc": 16}
    net = create_model("odonet", **kwargs).eval()
    path = save_checkpoint(
        Checkpoint(
            model_name="odonet",
            model_kwargs=kwargs,
            spec=PAPER_SPEC.model_dump(mode="json"),
            target_mean=MEAN,
            target_std=STD,
            model_state=net.state_dict(),
        ),
        tmp_path / "m.pt",
    )
    dataset = PairDataset(make_synthetic_store(tmp_path / "store", n_train=30, n_test=10))
    p = Predictor.from_checkpoint(path, mirror=True)
    got = p.predict_dataset(dataset, batch_size=7)  # several batches, a short last one
    x, _ = dataset.get_batch(np.arange(len(dataset)))
    assert got.shape == (len(dataset), 2)
    np.testing.assert_allclose(got, p.predict_batch(x), rtol=1e-6, atol=1e-9)
    other = PairDataset(make_synthetic_store(tmp_path / "s16", spec=get_spec("vlp16_rows"), n_train=20, n_test=10))
    with pytest.raises(SpecMismatchError, match="n_rows"):
        p.predict_dataset(other)


def test_devices_and_the_public_import(model):
    import lidarodom

    assert lidarodom.Predictor is Predictor
    assert Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD).device == torch.device("cpu")
    with pytest.raises(ValueError, match="CPU"):
        Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, backend="onnx", device="meta")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_the_torch_backend_on_cuda_matches_the_cpu(model, scans):
    images = [make_image(s, spec=PAPER_SPEC) for s in scans]
    pairs = np.stack([make_pair(images[k], images[k - 1]) for k in range(1, 5)])
    cpu = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, mirror=True).predict_batch(pairs)
    gpu_model = copy.deepcopy(model).cuda()
    gpu = Predictor(gpu_model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, mirror=True)
    assert gpu.device.type == "cuda"
    np.testing.assert_allclose(gpu.predict_batch(torch.from_numpy(pairs)), cpu, rtol=1e-3, atol=1e-5)
    stream = [e for e in gpu.predict_scans(scans, [0.1 * k for k in range(5)]) if e]
    np.testing.assert_allclose([[e.speed, e.yaw_rate] for e in stream], cpu, rtol=1e-3, atol=1e-5)


def test_speed_is_never_negative(model, scans):
    # A mean far below zero makes the raw regression negative; the odometer's speed is not.
    p = Predictor(model, spec=PAPER_SPEC, target_mean=[-50.0, 0.01], target_std=STD)
    pairs = np.stack([make_pair(make_image(scans[k + 1]), make_image(scans[k])) for k in range(4)])
    out = p.predict_batch(pairs)
    assert np.all(out[:, 0] == 0.0)
    unclamped = Predictor(model, spec=PAPER_SPEC, target_mean=[50.0, 0.01], target_std=STD).predict_batch(pairs)
    np.testing.assert_allclose(out[:, 1], unclamped[:, 1])  # the yaw rate is left alone
    assert np.all(unclamped[:, 0] > 0)
    mirrored = Predictor(model, spec=PAPER_SPEC, target_mean=[-50.0, 0.01], target_std=STD, mirror=True)
    assert np.all(mirrored.predict_batch(pairs)[:, 0] == 0.0)  # clamped after the mirror average


def _small_checkpoint(path, seed: int):
    from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

    torch.manual_seed(seed)
    kwargs = {"width": 8, "fc": 16, "input_shape": [2, *PAPER_SPEC.shape]}
    net = create_model("odonet", **kwargs).eval()
    ckpt = Checkpoint(
        model_name="odonet",
        model_kwargs=kwargs,
        spec=PAPER_SPEC.model_dump(mode="json"),
        target_mean=MEAN,
        target_std=STD,
        model_state=net.state_dict(),
    )
    return save_checkpoint(ckpt, path)


def _estimates(predictor, scans) -> np.ndarray:
    return np.array([[e.speed, e.yaw_rate] for e in predictor.predict_scans(scans, [0.1 * k for k in range(5)]) if e])


@pytest.mark.slow
def test_the_exported_graph_is_cached_beside_the_checkpoint(scans, tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra")
    import lidarodom
    import lidarodom.inference.backends as backends

    path = _small_checkpoint(tmp_path / "best.pt", seed=0)
    first = Predictor.load(path, backend="onnx-int8", cache=True)
    cached = first.cached_graph
    assert not first.cache_hit and first.backend == "onnx-int8"
    assert cached.parent == tmp_path and cached.name.startswith("best.pt.onnx-int8-")
    before = cached.stat()
    with monkeypatch.context() as m:  # a second start: the graph comes from the cache, nothing is exported
        m.setattr(backends, "export_graph", lambda *a, **k: pytest.fail("exported again"))
        second = Predictor.load(path, backend="onnx-int8", cache=True)
    assert second.cache_hit and second.cached_graph == cached and second.backend == "onnx-int8"
    after = cached.stat()
    assert (after.st_ino, after.st_mtime_ns, after.st_size) == (before.st_ino, before.st_mtime_ns, before.st_size)
    np.testing.assert_array_equal(_estimates(second, scans), _estimates(first, scans))
    uncached = Predictor.from_checkpoint(path, backend="onnx-int8")  # the graph exported in memory, as before
    np.testing.assert_allclose(_estimates(uncached, scans), _estimates(first, scans), rtol=1e-6, atol=1e-9)
    assert uncached.cached_graph is None

    # a changed checkpoint: another key, exported anew, and the stale graph is removed
    _small_checkpoint(path, seed=1)
    third = Predictor.load(path, backend="onnx-int8", cache=True)
    assert not third.cache_hit and third.cached_graph != cached and not cached.exists()
    # so do other export settings: the fp32 backend, another lidarodom version
    fp32 = Predictor.load(path, backend="onnx", cache=True)
    assert fp32.backend == "onnx" and not fp32.cache_hit and fp32.cached_graph.name.startswith("best.pt.onnx-")
    monkeypatch.setattr(lidarodom, "__version__", "99.0")
    upgraded = Predictor.load(path, backend="onnx-int8", cache=True)
    assert not upgraded.cache_hit and upgraded.cached_graph != third.cached_graph
    assert sorted(p.name for p in tmp_path.glob("best.pt.*.onnx")) == sorted(
        [fp32.cached_graph.name, upgraded.cached_graph.name]
    )
    assert not list(tmp_path.glob(".*")), "no temporary files left"


@pytest.mark.slow
def test_an_unwritable_cache_only_costs_the_export(scans, tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra")
    import lidarodom.io_utils

    def refuse(*args, **kwargs):
        raise PermissionError("read-only")

    monkeypatch.setattr(lidarodom.io_utils, "atomic_write_bytes", refuse)
    path = _small_checkpoint(tmp_path / "best.pt", seed=0)
    predictor = Predictor.load(path, backend="onnx-int8", cache=True)
    assert predictor.cached_graph is None and not predictor.cache_hit and len(_estimates(predictor, scans)) == 4
    assert not list(tmp_path.glob("best.pt.*"))


@pytest.mark.slow
def test_a_cached_start_does_not_import_torch(tmp_path):
    """What makes `lidarodom live best.pt` start in ~2 s: torch's import alone is ~2 s on 2 cores."""
    pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra")
    import subprocess
    import sys

    path = _small_checkpoint(tmp_path / "best.pt", seed=0)
    Predictor.load(path, backend="onnx-int8", cache=True)
    code = (
        "import sys; from lidarodom.inference.predictor import Predictor; from lidarodom.live import LivePipeline; "
        f"p = Predictor.load({str(path)!r}, backend='onnx-int8', cache=True); LivePipeline(p); "
        "print(p.cache_hit, 'torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["True", "False"]


def test_the_bundled_models_graph_is_cached_in_the_users_cache_folder_not_the_package(tmp_path, monkeypatch):
    """A read-only site-packages, or a checkout that `live default` would dirty: never write into the package."""
    from lidarodom.inference.graph_cache import cached_graph_path
    from lidarodom.models.bundled import resolve_model_path

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    bundled = resolve_model_path("default")
    path = cached_graph_path(bundled, "onnx-int8", key="k")
    assert path == tmp_path / "cache" / "lidarodom" / "graphs" / f"{Path(bundled).name}.onnx-int8-k.onnx"
    mine = tmp_path / "runs" / "best.pt"  # a user's checkpoint: beside it, as before
    assert cached_graph_path(mine, "onnx", key="k") == tmp_path / "runs" / "best.pt.onnx-k.onnx"
