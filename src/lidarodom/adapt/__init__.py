"""Adapting the network to a vehicle from its own recordings, without ground truth (``lidarodom adapt``).

The labels come from a teacher (:mod:`lidarodom.adapt.teacher`): KISS-ICP run forward and
backward over the full scans of each recording, its pairs weighed by how well the two passes
agree, the doubtful ones dropped.  The head's last layer is refitted on the kept pairs with simulated
pairs rehearsed alongside (:mod:`lidarodom.adapt.fit`), and the sigma calibrated on held-out teacher
residuals (:mod:`lidarodom.adapt.calibrate`).  docs/adapt.md says why each piece is there.
"""

from lidarodom.adapt.config import AdaptConfig, AdaptError
from lidarodom.adapt.run import AdaptResult, adapt

__all__ = ["AdaptConfig", "AdaptError", "AdaptResult", "adapt"]
