#!/usr/bin/env bash
# The package as a user gets it: build the wheel, install it into a fresh venv
# (dependencies pinned by constraints.txt) and run a calibration round,
# simulate -> calibrate -> validate, from an empty folder outside the
# repository.  Fails if the bundled robots are missing from the wheel or the
# round does not recover the simulated robot.
#
#   bash scripts/wheel_round.sh        (make wheel-round; .ci/run runs it)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-$repo/.venv/bin/python}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

echo "wheel-round: building the wheel"
"$python" -m pip wheel --no-deps --progress-bar off --disable-pip-version-check -w "$work/dist" "$repo"
wheel="$(ls "$work"/dist/mc_pin-*.whl)"
echo "wheel-round: contents of $(basename "$wheel"):"
"$python" -m zipfile -l "$wheel"

echo "wheel-round: installing it into a fresh venv (about 2 minutes)"
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --progress-bar off --disable-pip-version-check -c "$repo/constraints.txt" "$wheel"

mkdir "$work/round"
cd "$work/round"
export PATH="$work/venv/bin:$PATH"
echo "wheel-round: in an empty folder $(pwd), with $(command -v mc-pin)"
set -x
mc-pin --version
mc-pin info hexapod > /dev/null
mc-pin info tricept > /dev/null
mc-pin simulate multicraft --out data.csv --truth truth.json --seed 1
mc-pin calibrate multicraft data.csv --out calibrated.urdf --report report.json
mc-pin validate multicraft calibrated.urdf --truth truth.json --json validation.json
set +x
python - <<'PY'
import json

summary = json.load(open("validation.json"))
reduction = summary["reduction_percent"]
print(f"wheel-round: reduction of the mean position error {reduction:.3f} %")
assert reduction > 99.0, "the installed wheel's calibration did not recover the simulated robot"
PY
echo "wheel-round: passed"
