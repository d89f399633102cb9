"""The rosbag2 around lidarodom's MCAP: the bag folder, its records for the ROS 2 profile, ``metadata.yaml``.

A path given for the output names a rosbag2 folder (:func:`bag_layout`): ``estimates.mcap``
becomes the folder ``estimates/`` holding ``estimates.mcap`` (the name the user typed) and
``metadata.yaml``; a path without the ``.mcap`` suffix is the folder itself, its file named as
rosbag2 names one (``NAME_0.mcap``).  ``ros2 bag play estimates/`` and
``rosbags.highlevel.AnyReader([Path("estimates")])`` read the folder; MCAP tools (Foxglove,
``mcap info``) open the file inside it.

The MCAP follows the MCAP ``ros2`` profile as rosbag2's own storage plugin writes it: the header
profile ``ros2``, schemas ``ros2msg``, messages ``cdr``, ``offered_qos_profiles`` (and
``topic_type_hash``) on every channel, and a metadata record ``rosbag2`` with ``ROS_DISTRO``.
``metadata.yaml`` is version 8 of the rosbag2 format (Iron's; its QoS fields are integers, as
Humble's too; rosbags reads up to version 9), computed from the finished file's summary
(:func:`write_bag_metadata`), so a recovered recording gets the same one.

:class:`BagFolder` builds the folder under a temporary name and renames it into place, so a
failure leaves no folder that looks complete.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import shutil
import tempfile
from pathlib import Path

from lidarodom.inference.mcap_recovery import PartialRecordingExists, Recovery, partial_path, recover_mcap
from lidarodom.io_utils import atomic_write_text

__all__ = [
    "BAG_VERSION",
    "DEFAULT_QOS",
    "ROS_DISTRO",
    "WRITTEN_BY",
    "BagFolder",
    "bag_layout",
    "cdr_converter",
    "channel_metadata",
    "recover_bag",
    "ros2_typestore",
    "write_bag_metadata",
]

log = logging.getLogger(__name__)

ROS_DISTRO = "humble"  # the message definitions written are rosbags' ROS 2 Humble type store
BAG_VERSION = 8
WRITTEN_BY = "lidarodom"  # custom_data.written_by: a bag --force may replace
_INFINITE = "    sec: 9223372036\n    nsec: 854775807"  # rmw's infinite duration as Humble's rosbag2 records it
# What rosbag2 records for a default rclcpp publisher (reliable, volatile; history and depth are not
# discovered, so rosbag2 writes them as unknown/0): ``ros2 bag play`` offers the same.
DEFAULT_QOS = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n"
    f"  deadline:\n{_INFINITE}\n  lifespan:\n{_INFINITE}\n  liveliness: 1\n"
    f"  liveliness_lease_duration:\n{_INFINITE}\n  avoid_ros_namespace_conventions: false"
)


def bag_layout(path: str | os.PathLike) -> tuple[Path, str]:
    """(bag folder, MCAP file name in it) for an output path: ``est.mcap`` -> (``est``, ``est.mcap``),
    ``est_bag`` -> (``est_bag``, ``est_bag_0.mcap``)."""
    path = Path(path)
    if path.name.lower() == ".mcap":
        raise ValueError(f"{path}: give the recording a name (e.g. estimates.mcap)")
    if path.suffix.lower() == ".mcap":
        return path.with_name(path.stem), path.name
    return path, f"{path.name}_0.mcap"


def channel_metadata(qos: str | None = None, type_hash: str = "") -> dict[str, str]:
    """A channel's metadata under the ROS 2 profile: its offered QoS (rosbag2's YAML), its type hash."""
    meta = {"offered_qos_profiles": qos or DEFAULT_QOS}
    if type_hash:
        meta["topic_type_hash"] = type_hash
    return meta


def is_lidarodom_bag(folder: Path) -> bool:
    """True when ``folder`` is a rosbag2 this module wrote (its metadata.yaml says so)."""
    meta = folder / "metadata.yaml"
    if not meta.is_file():
        return False
    from ruamel.yaml import YAML

    try:
        info = YAML(typ="safe").load(meta.read_text())["rosbag2_bagfile_information"]
    except Exception:  # not a metadata file we can read: not ours to replace
        return False
    return (info.get("custom_data") or {}).get("written_by") == WRITTEN_BY


class BagFolder:
    """The bag folder of ``path`` (:func:`bag_layout`), built under a temporary name.

    Streaming, the temporary folder is ``BAG.partial`` (what a crash leaves, for
    :func:`recover_bag`), else a hidden one beside it.  An
    existing bag folder is refused unless ``force`` and it is one lidarodom wrote (a user's
    folder, or the input bag, is never replaced); ``force`` also records over a ``BAG.partial``.
    """

    def __init__(self, path: str | os.PathLike, *, streaming: bool, force: bool = False) -> None:
        self.bag, self.file_name = bag_layout(path)
        self.streaming = streaming
        if self.bag.exists() and not (force and self.bag.is_dir() and is_lidarodom_bag(self.bag)):
            hint = "pass --force to replace it" if is_lidarodom_bag(self.bag) else "it is not a bag lidarodom wrote"
            raise FileExistsError(f"{self.bag}: exists (the rosbag2 folder of {path}); {hint}, or choose another name")
        self._replace = self.bag.exists()  # allowed just above: replaced at commit, never before
        self.bag.parent.mkdir(parents=True, exist_ok=True)
        if streaming:
            self.folder = partial_path(self.bag)
            if self.folder.exists():
                if not force:
                    raise PartialRecordingExists(
                        f"{self.folder}: exists, left by a recording that did not finish (or not lidarodom's); "
                        f"recover it first (lidarodom.inference.ros_bag.recover_bag, or `mcap recover "
                        f"{self.folder / self.file_name} -o FILE`; docs/realtime.md), move it away, or pass --force "
                        "to record over it"
                    )
                _remove(self.folder)
            self.folder.mkdir()
        else:
            self.folder = Path(tempfile.mkdtemp(dir=self.bag.parent, prefix=f".{self.bag.name}.", suffix=".tmp"))
        self.mcap = self.folder / self.file_name
        try:
            self.file = open(self.mcap, "xb")  # noqa: SIM115 - closed by commit()/discard()/keep()
        except BaseException:
            shutil.rmtree(self.folder, ignore_errors=True)
            raise

    @property
    def final_mcap(self) -> Path:
        return self.bag / self.file_name

    def flush(self) -> None:
        self.file.flush()  # into the OS: what a killed process wrote survives it (no fsync: power cuts may not)

    def commit(self) -> Path:
        """Close the MCAP, write metadata.yaml beside it, rename the folder onto the bag; the bag folder."""
        if self.file.closed:
            return self.bag
        self.file.close()
        write_bag_metadata(self.folder)
        if self.bag.exists() and not self._replace:
            raise FileExistsError(f"{self.bag}: appeared while recording (another program's?); not replaced")
        if self.bag.exists():  # checked at the start: a lidarodom bag, --force
            old = Path(tempfile.mkdtemp(dir=self.bag.parent, prefix=f".{self.bag.name}.", suffix=".old"))
            os.replace(self.bag, old / self.bag.name)
            try:
                os.replace(self.folder, self.bag)
            except BaseException:  # the old bag back where it was: never neither
                os.replace(old / self.bag.name, self.bag)
                old.rmdir()
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self.folder, self.bag)
        return self.bag

    def discard(self) -> None:
        if not self.file.closed:
            self.file.close()
        shutil.rmtree(self.folder, ignore_errors=True)

    def keep(self) -> None:
        """Close without renaming: ``BAG.partial`` stays, its MCAP readable up to its last complete chunk."""
        if not self.file.closed:
            with contextlib.suppress(OSError):  # the flush that failed again (a full disk): what reached the OS stays
                self.file.close()


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink()


def write_bag_metadata(folder: str | os.PathLike, *, custom: dict[str, str] | None = None) -> Path:
    """``FOLDER/metadata.yaml`` (rosbag2 version 8) for the one indexed MCAP in ``folder``, from its summary."""
    from mcap.reader import make_reader
    from ruamel.yaml import YAML

    folder = Path(folder)
    files = sorted(folder.glob("*.mcap"))
    if len(files) != 1:
        raise ValueError(f"{folder}: expected one .mcap file for the bag, found {[f.name for f in files]}")
    with open(files[0], "rb") as fh:
        summary = make_reader(fh).get_summary()
    if summary is None or summary.statistics is None:
        raise ValueError(f"{files[0]}: has no summary (a recording never closed); recover it first")
    stats = summary.statistics
    start = int(stats.message_start_time) if stats.message_count else 0
    duration = int(stats.message_end_time) - start if stats.message_count else 0
    topics = []
    for cid, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        topic = {
            "name": channel.topic,
            "type": schema.name if schema else "",
            "serialization_format": channel.message_encoding,
            "offered_qos_profiles": channel.metadata.get("offered_qos_profiles", DEFAULT_QOS),
            "type_description_hash": channel.metadata.get("topic_type_hash", ""),
        }
        topics.append({"topic_metadata": topic, "message_count": int(stats.channel_message_counts.get(cid, 0))})
    info = {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": [files[0].name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": int(stats.message_count),
        "topics_with_message_count": topics,
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": files[0].name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": int(stats.message_count),
            }
        ],
        "custom_data": {"written_by": WRITTEN_BY, **(custom or {})},
        "ros_distro": ROS_DISTRO,
    }
    yaml, text = YAML(typ="safe"), io.StringIO()
    yaml.default_flow_style = False
    yaml.dump({"rosbag2_bagfile_information": info}, text)
    return atomic_write_text(folder / "metadata.yaml", text.getvalue())


def recover_bag(partial: str | os.PathLike, out: str | os.PathLike | None = None) -> Recovery:
    """A complete rosbag2 at ``out`` (default: ``partial`` without ``.partial``) of what a streaming
    recording's ``BAG.partial`` folder holds: its MCAP recovered (:func:`recover_mcap`), then metadata.yaml.

    Built in a temporary folder and renamed, never over an existing ``out``; ``partial`` is left
    as it is (remove it once the bag is checked).
    """
    partial = Path(partial)
    files = sorted(partial.glob("*.mcap")) if partial.is_dir() else []
    if len(files) != 1:
        raise ValueError(f"{partial}: not a recording's .partial folder (expected one .mcap file in it)")
    out = Path(out) if out is not None else partial.with_name(partial.name.removesuffix(".partial"))
    if out.exists():
        raise FileExistsError(f"{out}: exists; give another name for the recovered bag")
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        recovery = recover_mcap(files[0], tmp / files[0].name)
        write_bag_metadata(tmp)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Recovery(out / files[0].name, recovery.messages, recovery.complete, recovery.stopped_by)


def ros2_typestore(reader):
    """The bag's types, with ROS 2's Header (no ``seq``) when the bag is ROS 1 (as ``rosbags-convert`` does)."""
    if reader.is2:
        return reader.typestore
    from rosbags.typesys import Stores, get_typestore

    header = get_typestore(Stores.ROS2_HUMBLE).fielddefs["std_msgs/msg/Header"]
    store = get_typestore(Stores.EMPTY)
    store.register({**reader.typestore.fielddefs, "std_msgs/msg/Header": header})
    return store


def cdr_converter(reader, target, msgtype: str):
    """raw message of the bag -> CDR bytes of ``target``'s definition (rosbags' own converter)."""
    from rosbags.convert.converter import generate_message_converter

    said = io.StringIO()
    with contextlib.redirect_stdout(said):  # it echoes a migration; the library logs instead
        convert = generate_message_converter(
            reader.typestore, target, msgtype, msgtype, {}, src_is2=reader.is2, dst_is2=True
        )
    if said.getvalue().strip():
        log.info("%s", said.getvalue().strip())
    return convert
