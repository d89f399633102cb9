"""The model shipped inside the package: ``default`` wherever a checkpoint path is asked for.

``load_checkpoint("default")``, ``Predictor.from_checkpoint("default")``,
``lidarodom evaluate default DATA``, ``lidarodom live default``, ``lidarodom train STORE
--init default``.  The file is ``models/bundled/default.pt`` (package data); how it was made
is ``models/bundled/README.md`` (the commands) and ``models/bundled/provenance.json`` (its
sha256, every training stage with its parent's hash, the commit, the store seeds), which
:func:`bundled_provenance` reads.  A file literally named ``default`` is reached as ``./default``.

The names live in :mod:`lidarodom.models.locate` (finding the file) and
:mod:`lidarodom.models.packaging` (making one); this module gathers them, so that neither the
checkpoint reader nor the packager imports the other's module.
"""

from __future__ import annotations

import json
from typing import Any

from lidarodom.models.locate import (
    BUNDLED_DIR,
    DEFAULT_MODEL,
    PROVENANCE_FILE,
    bundled_model_path,
    resolve_model_path,
)
from lidarodom.models.packaging import MAX_BUNDLED_BYTES, package_checkpoint

__all__ = [
    "BUNDLED_DIR",
    "DEFAULT_MODEL",
    "MAX_BUNDLED_BYTES",
    "PROVENANCE_FIELDS",
    "PROVENANCE_FILE",
    "STAGE_FIELDS",
    "bundled_model_path",
    "bundled_provenance",
    "package_checkpoint",
    "resolve_model_path",
]

# The documented fields of provenance.json (models/bundled/README.md, "How it was made") ...
PROVENANCE_FIELDS = (
    "file",
    "sha256",
    "bytes",
    "lidarodom_commit",
    "date",
    "model",
    "recipe",
    "selection",
    "calibration",
    "packaging",
    "stages",
    "unknown",
)
# ... and of each of its stages, in training order.  A parent known only by the commit that
# shipped it has ``parent_sha256`` None and says so in ``parent``.
STAGE_FIELDS = (
    "stage",
    "parent",
    "parent_sha256",
    "parent_packaged",
    "command",
    "stores",
    "epochs",
    "overrides",
    "score_unseen_town",
)


def bundled_provenance() -> dict[str, Any]:
    """provenance.json of the bundled model as a dict; ValueError naming the file if a field is missing.

    Example: ``bundled_provenance()["sha256"]`` is the sha256 of ``default.pt``.
    """
    try:
        data = json.loads(PROVENANCE_FILE.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{PROVENANCE_FILE}: this install has no provenance of the bundled model") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{PROVENANCE_FILE}: not valid JSON ({exc})") from None
    missing = [name for name in PROVENANCE_FIELDS if name not in data]
    for stage in data.get("stages", []):
        missing += [f"stages[{stage.get('stage', '?')}].{name}" for name in STAGE_FIELDS if name not in stage]
    if missing:
        raise ValueError(f"{PROVENANCE_FILE}: missing field(s) {', '.join(missing)}")
    return data
