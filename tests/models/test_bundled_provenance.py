"""provenance.json says how default.pt was made, as data, and names the very file shipped."""

from __future__ import annotations

import hashlib
import json
import re

from lidarodom.models.bundled import (
    PROVENANCE_FIELDS,
    PROVENANCE_FILE,
    STAGE_FIELDS,
    bundled_model_path,
    bundled_provenance,
)
from lidarodom.models.checkpoint import load_checkpoint

HEX40, HEX64 = re.compile(r"^[0-9a-f]{40}$"), re.compile(r"^[0-9a-f]{64}$")


def test_the_provenance_names_the_shipped_file_by_its_hash():
    prov = bundled_provenance()
    path = bundled_model_path()
    assert prov["file"] == path.name
    assert prov["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert prov["bytes"] == path.stat().st_size


def test_the_provenance_has_the_documented_fields():
    prov = json.loads(PROVENANCE_FILE.read_text())
    assert set(PROVENANCE_FIELDS) <= set(prov)
    assert HEX40.match(prov["lidarodom_commit"]) and re.match(r"^\d{4}-\d{2}-\d{2}T", prov["date"])
    assert [s["stage"] for s in prov["stages"]] == list(range(1, 13))
    for stage in prov["stages"]:
        assert set(STAGE_FIELDS) <= set(stage), stage["stage"]
        assert stage["parent_sha256"] is None or HEX64.match(stage["parent_sha256"])
        if stage["parent_packaged"] is not None:
            assert HEX40.match(stage["parent_packaged"]["commit"]) and HEX64.match(stage["parent_packaged"]["sha256"])
        for store in stage["stores"]:
            assert store["preset"] in ("paper", "demo", "scenes") and all(isinstance(s, int) for s in store["seeds"])
    assert prov["unknown"], "what is not knowable is said"


def test_the_provenance_holds_store_seeds_not_temporary_paths():
    text = PROVENANCE_FILE.read_text()
    assert "/tmp" not in text and '.store"' not in text


def test_the_last_stage_starts_from_the_file_its_own_record_names():
    prov = bundled_provenance()
    refit = load_checkpoint("default").metrics["head_refit"]
    assert prov["stages"][-1]["parent_sha256"] == refit["source_sha256"]
    assert prov["stages"][-1]["epochs"] == refit["epochs"]
