"""Several recordings opened at once, each with the reader options its format takes.

An option none of the recordings' formats takes is refused rather than silently ignored:
the message names the option (as the caller spells it, e.g. a command-line flag), the
recordings' formats and the formats that do take it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

from lidarodom.sources.base import Sequence as Recording
from lidarodom.sources.base import SourceError

__all__ = ["format_choices", "open_sources", "takers"]


def format_choices() -> tuple[str, ...]:
    """``auto`` and every registered format (:data:`lidarodom.sources.FORMATS`, the one list)."""
    from lidarodom.sources import FORMATS

    return ("auto", *FORMATS)


def takers(option: str) -> list[str]:
    """The formats whose reader takes ``option``."""
    from lidarodom.sources import FORMATS

    return [fmt for fmt, (_, _, options) in FORMATS.items() if option in options]


def open_sources(
    paths: Sequence[str | os.PathLike],
    fmt: str = "auto",
    options: Mapping[str, object] | None = None,
    *,
    sensor: str | None = None,
    names: Mapping[str, str] | None = None,
) -> list[Recording]:
    """Every sequence of ``paths``, each recording opened with the ``options`` its format takes.

    ``options`` left None (or ``labels`` ``auto``) are not given; one that none of the recordings
    takes is a :class:`SourceError`.  ``sensor``: the sensor (any name :func:`lidarodom.sensors.get_sensor`
    knows) set on every sequence, where the format does not say.  ``names``: how the messages
    spell each option and the sensor (default: the option's own name).
    """
    from lidarodom.sensors import get_sensor
    from lidarodom.sources import FORMATS, guess_format, open_source

    names = names or {}
    if fmt not in format_choices():
        raise SourceError(f"{names.get('format', 'format')} must be one of {', '.join(format_choices())}, not {fmt!r}")
    given = {k: v for k, v in (options or {}).items() if v is not None and not (k == "labels" and v == "auto")}
    formats = [guess_format(path) if fmt == "auto" else fmt for path in paths]
    for option, value in given.items():
        flag, formats_taking = names.get(option, option), takers(option)
        if not any(f in formats_taking for f in formats):
            found = ", ".join(f"{path} (format {f})" for path, f in zip(paths, formats))
            raise SourceError(
                f"{flag} {value}: does not apply to {found}; it is for {' and '.join(formats_taking)} recordings. "
                f"Leave {flag} out"
            )
    try:
        sensor_name = get_sensor(sensor).name if sensor else None
    except ValueError as exc:
        raise SourceError(f"{names.get('sensor', 'sensor')}: {exc}") from None
    sequences = []
    for path, f in zip(paths, formats):
        sequences += open_source(path, f, **{k: v for k, v in given.items() if k in FORMATS[f][2]})
    for seq in sequences if sensor_name else ():
        seq.sensor = sensor_name
    return sequences
