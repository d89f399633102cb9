"""The simulated drives an adaptation rehearses and validates on, simulated once into the run folder.

Two drives of the recordings' sensor (the simulator has every sensor of the table): a
rehearsal drive through the town's area A with curves and stops, and a validation drive
unlike the recordings and the rehearsal: a different route through area B, after the
rehearsal's seed, at town speeds.  The store lives in ``RUN/rehearsal.store`` and is
reused by a rerun (``stream_to_store`` is appendable and idempotent).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from lidarodom.image import ImageSpec

__all__ = ["REHEARSAL_SEED", "rehearsal_store"]

log = logging.getLogger(__name__)

#: Never a seed of the bundled model's training towns (0-83) nor of a benchmark's (1000+): a town
#: the model has not seen, so the validation drive measures what simulation taught, not memory.
REHEARSAL_SEED = 907


def rehearsal_config(sensor: str, *, rehearsal_frames: int, validation_frames: int):
    """The :class:`~lidarodom.sim.SimConfig` of the two drives (``sensor``: a name of the sensor table)."""
    from lidarodom.sim import DriveConfig, SimConfig
    from lidarodom.sim.vehicle import DriveStyle

    curvy = DriveStyle(turn_weight=4.0, stop_probability=0.15, street_speed_kmh=(30.0, 55.0))
    return SimConfig(
        seed=REHEARSAL_SEED,
        preset="adapt-rehearsal",
        sensor=sensor,
        drives=[
            DriveConfig(sequence="00", role="train", n_frames=rehearsal_frames, areas="A", skip_s=5.0, style=curvy),
            DriveConfig(
                sequence="01",
                role="val",
                n_frames=validation_frames,
                areas="B",
                skip_s=15.0,
                style=DriveStyle(turn_weight=2.0),
            ),
        ],
    )


def rehearsal_store(
    run_dir: Path,
    sensor: str,
    *,
    spec: ImageSpec,
    rehearsal_frames: int,
    validation_frames: int,
    on_progress: Callable[[str, int, int], None] | None = None,
) -> Path:
    """``RUN/rehearsal.store`` with the two drives (simulated now unless a previous run did)."""
    from lidarodom.sim import Simulation
    from lidarodom.sim.to_store import stream_to_store

    store = run_dir / "rehearsal.store"
    cfg = rehearsal_config(sensor, rehearsal_frames=rehearsal_frames, validation_frames=validation_frames)
    log.info("simulating %d + %d %s frames to rehearse and validate on", rehearsal_frames, validation_frames, sensor)
    stream_to_store(Simulation(cfg), store, spec=spec, on_progress=on_progress)
    return store
