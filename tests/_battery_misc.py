"""Round two of the bad-input battery: leftover Python wording (case 29) and the one sensor rule (case 27)."""

from __future__ import annotations

from _battery import SMALL_CORRNET, Case, build, checkpoint, kitti, store

PYTHONIC = ("Traceback", "np.float64", "{'", "Value error", "validation error", "errors.pydantic.dev", "input_value")


def _nothing(name: str):
    def check(tmp, _out):
        assert not (tmp / name).exists(), sorted(p.name for p in (tmp / name).iterdir())

    return check


# ----------------------------------------------------------------------------- 29 leftover Python wording
def build_labels_imu(tmp, _):
    return ["build", str(kitti(tmp, n=4)), "--out", str(tmp / "st"), "--labels", "imu"]


def build_option(flag: str, value: str):
    def setup(tmp, _):
        return ["build", str(kitti(tmp, n=4)), "--out", str(tmp / "st"), flag, value]

    return setup


CASES: dict[str, Case] = {
    "r2_29a build --labels imu without imu.csv": Case(
        build_labels_imu, 1, ("imu.csv", "--labels imu", "--labels poses"), absent=(*PYTHONIC, "labels='imu'")
    ),
    "r2_29b build --executor unknown": Case(
        build_option("--executor", "fork"),
        1,
        ("--executor fork", "process", "thread"),
        absent=(*PYTHONIC, "executor must"),
        check=_nothing("st"),
    ),
    "r2_29c build --image-dtype unknown": Case(
        build_option("--image-dtype", "int7"),
        1,
        ("--image-dtype int7", "float16, float32, uint8"),
        absent=(*PYTHONIC, "('float16'"),
        check=_nothing("st"),
    ),
}


def train_split_unknown(tmp, _):
    return ["train", str(store(tmp)), "--out", str(tmp / "run"), "--split", "foo"]


def refit_negative_lr(tmp, _):
    ckpt = checkpoint(tmp / "c.pt", model="corrnet", kwargs=SMALL_CORRNET)
    return ["refit-head", str(ckpt), str(store(tmp)), "--out", str(tmp / "rh.pt"), "--lr", "-1"]


def predict_cut_checkpoint(tmp, _):
    whole = checkpoint(tmp / "whole.pt").read_bytes()
    (tmp / "cut.pt").write_bytes(whole[: len(whole) // 2])
    return ["predict", str(kitti(tmp, n=4)), "--model", str(tmp / "cut.pt"), "--out", str(tmp / "e.csv")]


def train_negative_width(tmp, _):
    return ["train", str(store(tmp)), "--out", str(tmp / "run"), "--set", "model.kwargs.width=-2"]


# ----------------------------------------------------------------------------- 27 one sensor rule
def predict_vlp16_model_on_kitti(*extra: str):
    def setup(tmp, _):
        ckpt = checkpoint(tmp / "v.pt", sensors=["vlp16"])
        return ["predict", str(kitti(tmp, n=4)), "--model", str(ckpt), "--out", str(tmp / "e.csv"), *extra]

    return setup


def predict_refused_wrote_nothing(tmp, _out):
    assert not (tmp / "e.csv").exists()


def refit_vlp16_model_on_kitti(tmp, _):
    ckpt = checkpoint(tmp / "v.pt", sensors=["vlp16"], model="corrnet", kwargs=SMALL_CORRNET)
    build(kitti(tmp, n=6), tmp / "st")
    return ["refit-head", str(ckpt), str(tmp / "st"), "--out", str(tmp / "rh.pt")]


def refit_refused_wrote_nothing(tmp, _out):
    assert not (tmp / "rh.pt").exists()


def calibrate_vlp16_model_on_kitti(tmp, _):
    ckpt = checkpoint(tmp / "v.pt", sensors=["vlp16"], model="corrnet", kwargs=SMALL_CORRNET)
    return ["calibrate", str(ckpt), str(kitti(tmp, n=6)), "--out", str(tmp / "cal.pt")]


SENSOR_WORDS = ("vlp16", "hdl64e", "another beam layout", "--any-sensor")
CASES.update(
    {
        "r2_29d train --split unknown": Case(
            train_split_unknown, 1, ("--split 'foo'", "seq:TRAIN/VAL"), absent=(*PYTHONIC, "config: value")
        ),
        "r2_29e refit-head --lr -1": Case(refit_negative_lr, 2, ("--lr -1", "positive"), absent=PYTHONIC),
        "r2_29f predict with a cut-off checkpoint": Case(
            predict_cut_checkpoint, 1, ("cut.pt", "cut off"), absent=(*PYTHONIC, "miniz", "PytorchStreamReader")
        ),
        "r2_29g train --set model.kwargs.width=-2": Case(
            train_negative_width,
            1,
            ("model.kwargs width=-2", "positive whole number"),
            absent=(*PYTHONIC, "negative dimension"),
            check=_nothing("run"),
        ),
        "r2_27a predict: a single-sensor model on another sensor": Case(
            predict_vlp16_model_on_kitti(), 1, SENSOR_WORDS, check=predict_refused_wrote_nothing
        ),
        "r2_27b predict --any-sensor estimates, warned": Case(
            predict_vlp16_model_on_kitti("--any-sensor"), 0, ("warning", "another beam layout", "estimates")
        ),
        "r2_27c refit-head: a single-sensor model on another sensor": Case(
            refit_vlp16_model_on_kitti, 1, SENSOR_WORDS, check=refit_refused_wrote_nothing
        ),
        "r2_27d calibrate: the same rule": Case(calibrate_vlp16_model_on_kitti, 1, SENSOR_WORDS),
    }
)


def live_hdl64e_model_on_vlp16(tmp, _):
    ckpt = checkpoint(tmp / "h.pt", sensors=["hdl64e"])
    return ["live", str(ckpt), "--backend", "torch", "--sensor", "vlp16", "--port", "0", "--duration", "0.2"]


def export_keeps_sensors(tmp, _out):
    from lidarodom.inference import Predictor

    assert Predictor.load(str(tmp / "v.onnx")).sensors == ("vlp16",)


def export_vlp16_model(tmp, _):
    ckpt = checkpoint(tmp / "v.pt", sensors=["vlp16"])
    return ["export", str(ckpt), "--onnx", str(tmp / "v.onnx")]


CASES.update(
    {
        "r2_27e live: a single-sensor model on another --sensor": Case(
            live_hdl64e_model_on_vlp16, 1, ("hdl64e", "vlp16", "--any-sensor")
        ),
        "r2_27f an exported graph keeps its sensors for the rule": Case(
            export_vlp16_model, 0, ("v.onnx",), check=export_keeps_sensors
        ),
    }
)


def live_bad_host(tmp, _):
    return ["live", str(checkpoint(tmp / "m.pt")), "--backend", "torch", "--host", "999.1.1.1", "--duration", "0.2"]


CASES["r2_29h live --host that is no address"] = Case(
    live_bad_host, 1, ("999.1.1.1", "--host"), absent=(*PYTHONIC, "[Errno")
)


def predict_bundled_on_kitti(*extra: str):
    def setup(tmp, _):
        return ["predict", str(kitti(tmp, n=4)), "--out", str(tmp / "e.csv"), *extra]

    return setup


CASES.update(
    {
        "r2_27g predict: the bundled (VLP-16) model on HDL-64E scans": Case(
            predict_bundled_on_kitti(), 1, SENSOR_WORDS, check=predict_refused_wrote_nothing
        ),
        "r2_27h predict --any-sensor: the bundled model zero-shot, warned": Case(
            predict_bundled_on_kitti("--any-sensor"), 0, ("warning", "vlp16", "hdl64e", "3 estimates")
        ),
    }
)
