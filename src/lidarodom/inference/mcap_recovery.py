"""A recording that survives a crash: an MCAP written under ``PATH.partial`` and what a crash leaves of it.

:class:`~lidarodom.inference.ros_output.McapEstimateWriter` (``streaming=True``, what ``live
--mcap`` uses) builds its rosbag2 folder as :func:`partial_path` of the bag (``drive`` ->
``drive.partial``) and ends a chunk after every estimate, so the MCAP on disk always holds every
estimate but the one being written.  A clean close adds the index, the summary and
``metadata.yaml`` and renames the folder onto the bag (so a complete-looking bag is a complete
one); ``kill -9``, an out-of-memory kill or a crash leaves ``drive.partial/drive.mcap``: an MCAP
without its summary and footer.  The mcap readers read it linearly
(``mcap.reader.NonSeekingReader``: every message up to the cut, then an error at the end);
:func:`recover_mcap` (or ``mcap recover FILE -o OUT``, the mcap command-line tool) writes a
complete, indexed copy, and :func:`lidarodom.inference.ros_bag.recover_bag` a complete rosbag2.
:class:`PartialFile` is the same rule for a single file.  docs/realtime.md says the same for users.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

from lidarodom.io_utils import AtomicFile
from lidarodom.optional import require

__all__ = ["PARTIAL_SUFFIX", "PartialFile", "PartialRecordingExists", "Recovery", "partial_path", "recover_mcap"]

log = logging.getLogger(__name__)

PARTIAL_SUFFIX = ".partial"


def partial_path(path: str | os.PathLike) -> Path:
    """Where a streaming recording of ``path`` lives until it is closed: ``drive.mcap`` -> ``drive.mcap.partial``."""
    path = Path(path)
    return path.with_name(path.name + PARTIAL_SUFFIX)


class PartialRecordingExists(FileExistsError):
    """``PATH.partial`` is already there: a recording that did not finish (or a user's file)."""


class PartialFile:
    """``PATH.partial``, created for this recording only, renamed onto ``PATH`` by :meth:`commit`.

    Never opened over an existing file unless ``force`` (it may be the only copy of a
    crashed recording); :meth:`discard` removes it (a failed recording leaves nothing).
    """

    def __init__(self, path: str | os.PathLike, *, force: bool = False) -> None:
        self.path, self.partial = Path(path), partial_path(path)
        if self.path.is_dir():
            raise IsADirectoryError(f"{self.path}: is a folder; give a file name")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.file = open(self.partial, "wb" if force else "xb")  # noqa: SIM115 - closed by commit()/discard()
        except FileExistsError:
            raise PartialRecordingExists(
                f"{self.partial}: exists, left by a recording that did not finish (or not lidarodom's); "
                f"recover it first (`mcap recover {self.partial} -o {self.path}`, or lidarodom.inference."
                "mcap_recovery.recover_mcap; see docs/realtime.md), move it away, or pass --force to record over it"
            ) from None

    def flush(self) -> None:
        self.file.flush()  # into the OS: what a killed process wrote survives it (no fsync: power cuts may not)

    def commit(self) -> Path:
        if not self.file.closed:
            self.file.close()
            os.replace(self.partial, self.path)
        return self.path

    def discard(self) -> None:
        if not self.file.closed:
            self.file.close()
            self.partial.unlink(missing_ok=True)

    def keep(self) -> None:
        """Close without renaming: ``PATH.partial`` stays, readable up to its last complete chunk."""
        if not self.file.closed:
            with contextlib.suppress(OSError):  # the flush that failed again (a full disk): what reached the OS stays
                self.file.close()


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_mcap` got out of a recording."""

    path: Path
    messages: int
    complete: bool  # the source ended properly (its data section's end was there)
    stopped_by: str  # why reading stopped: '' when complete


def recover_mcap(partial: str | os.PathLike, out: str | os.PathLike, *, force: bool = False) -> Recovery:
    """A complete, indexed MCAP at ``out`` of every record ``partial`` holds up to where it was cut.

    Schemas, channels, messages and metadata are copied in order; a cut last chunk is
    dropped (it holds at most the estimate that was being written).  ``out`` is written
    atomically and never over an existing file unless ``force``.  ValueError when
    ``partial`` is not an MCAP file at all.
    """
    require("mcap.writer", extra="ros", purpose="recovering an MCAP needs the 'ros' extra (mcap)")
    from mcap.stream_reader import StreamReader

    partial, out = Path(partial), Path(out)
    if out.exists() and not force:
        raise FileExistsError(f"{out}: exists; pass force=True to overwrite it, or choose another name")
    with open(partial, "rb") as source:
        records = StreamReader(source).records
        try:
            header = next(records)
        except Exception:  # no magic, no header: mcap's own errors say so in its terms
            raise ValueError(f"{partial}: not an MCAP file (no MCAP header at its start); nothing to recover") from None
        with AtomicFile(out) as target:
            copied, stopped_by = _copy_records(records, target.file, header, partial)
    if stopped_by:
        log.warning("%s: %s; %d messages recovered into %s", partial, stopped_by, copied, out)
    return Recovery(out, copied, not stopped_by, stopped_by)


def _copy_records(records, target, header, partial: Path) -> tuple[int, str]:
    """Copy ``records`` (after the header) into a new MCAP on ``target``: (messages, why it stopped or '')."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, DataEnd, Message, Metadata, Schema
    from mcap.writer import Writer

    writer = Writer(target)
    writer.start(profile=getattr(header, "profile", ""), library=getattr(header, "library", "lidarodom"))
    schemas, channels, copied = {0: 0}, {}, 0
    stopped_by = "it ends without its summary (the recording was never closed)"
    try:
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                channels[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schemas[record.schema_id], dict(record.metadata)
                )
            elif isinstance(record, Message):
                writer.add_message(
                    channels[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence
                )
                copied += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
            elif isinstance(record, DataEnd):  # the rest is the summary: the copy writes its own
                stopped_by = ""
                break
    except EndOfFile:  # at the end of a record or inside one: everything before it is what the crash left
        pass
    except Exception:  # a cut record: everything before it is what a crash left, and kept
        stopped_by = "a record after these is damaged"
    writer.add_metadata("lidarodom_recovery", {"recovered_from": str(partial), "messages": str(copied)})
    writer.finish()
    return copied, stopped_by
