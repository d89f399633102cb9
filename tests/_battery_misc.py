"""Round two of the bad-input battery: leftover Python wording (case 29) and the one sensor rule (case 27)."""

from __future__ import annotations

from _battery import Case, kitti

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
