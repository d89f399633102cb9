#!/usr/bin/env bash
# Smoke test of the built wheel, as a user installs it: a fresh virtual environment outside
# the checkout, lidarodom from the wheel (not editable), then the tiny pipeline and the
# public API.  The heavy dependencies are not downloaded again: the fresh environment sees
# the project venv's site-packages through a .pth line (without running that folder's own
# .pth files, so the checkout's editable src/ is NOT on its path).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
venv_python="${1:-$repo/.venv/bin/python}"
work="$(mktemp -d -t lidarodom-wheel-XXXXXX)"
trap 'rm -rf "$work"' EXIT

"$venv_python" -m pip wheel --quiet --no-deps --no-build-isolation -w "$work/dist" "$repo"
"$venv_python" -m venv --without-pip "$work/venv"
deps="$("$venv_python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
fresh="$("$work/venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
echo "$deps" > "$fresh/project-deps.pth"
"$venv_python" -m pip --python "$work/venv/bin/python" install --quiet --no-deps --no-index "$work"/dist/*.whl

cd "$work"  # outside the checkout: nothing can come from src/
py="$work/venv/bin/python"
"$py" - <<'PY'
import lidarodom, pathlib
where = pathlib.Path(lidarodom.__file__).resolve()
assert "site-packages" in where.parts, f"lidarodom imported from {where}, not from the wheel"
from lidarodom import Predictor, evaluate, train, load_config  # the public API
assert load_config("default").model.name  # the recipes are package data
from lidarodom.models.bundled import bundled_model_path, bundled_provenance
import hashlib
assert bundled_provenance()["sha256"] == hashlib.sha256(bundled_model_path().read_bytes()).hexdigest()  # and its provenance
print("wheel:", where.parent)
PY
lo="$work/venv/bin/lidarodom"
"$lo" simulate --preset tiny --out sim --seed 1 > /dev/null
"$lo" build sim --out store > /dev/null
"$lo" train store --out run --epochs 1 --set run.precision=fp32 > /dev/null
"$lo" evaluate run/best.pt store --out report --baseline constant > /dev/null
test -s report/metrics.json
"$lo" predict sim --out estimates.csv > /dev/null  # the bundled model, shipped inside the wheel
test "$(head -1 estimates.csv)" = "sequence,frame,t,speed_kmh,yaw_rate_degs,speed_kmh_sigma,yaw_rate_degs_sigma,quality,valid,speed_kmh_true,yaw_rate_degs_true"
echo "wheel smoke: simulate, build, train, evaluate, predict (bundled model) from the installed wheel: ok"
