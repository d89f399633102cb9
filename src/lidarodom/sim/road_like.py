"""What the road scenery needs of a road: a protocol, so that it does not import the road builder.

:mod:`lidarodom.sim.roads` builds a :class:`~lidarodom.sim.roads.RoadWorld` and has
:func:`lidarodom.sim.road_scenery.dress_road` dress it; the scenery reads the road through
:class:`Road` (its centreline, its kind's cross-section and its configuration), which
``RoadWorld`` satisfies structurally.  The members are read-only properties so that a
``Literal`` road kind or a ``RoadConfig`` fits them.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["Road", "RoadCrossSection", "RoadKindConfig"]


class RoadCrossSection(Protocol):
    """What the scenery needs of a kind of road's layout (``roads._Kind`` is one); metres."""

    @property
    def paved(self) -> float: ...  # half width of the paved surface

    @property
    def embankment_m(self) -> float: ...  # amplitude of the terrain beside the road

    @property
    def sample_m(self) -> float: ...  # step of the surface's strips along the road


class RoadKindConfig(Protocol):
    """What the scenery needs of a road's configuration (``roads.RoadConfig`` is one)."""

    @property
    def kind(self) -> str: ...  # highway, rural, avenue, fields, suburb, carpark

    @property
    def parked_share(self) -> float: ...  # occupancy of the parking spaces


class Road(Protocol):
    """The road that :func:`dress_road` dresses (``roads.RoadWorld`` is one): its centreline and kind.

    A protocol (read-only members), so that the scenery depends on these few pieces and not on
    the module that builds roads, which calls it.
    """

    @property
    def config(self) -> RoadKindConfig: ...

    @property
    def s(self) -> np.ndarray: ...  # centreline arc length [m]

    @property
    def x(self) -> np.ndarray: ...  # centreline position at each s [m]

    @property
    def y(self) -> np.ndarray: ...

    @property
    def z(self) -> np.ndarray: ...  # centreline height at each s [m]

    @property
    def footprints(self) -> list[np.ndarray]: ...  # house footprints: the scenery appends those it builds

    @property
    def kind(self) -> RoadCrossSection: ...

    @property
    def length(self) -> float: ...

    def at(self, s, offset=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...
