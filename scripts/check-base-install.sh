#!/usr/bin/env bash
# CI check of the install profiles (README, "Install profiles"): a second virtualenv with only
# the base install (`pip install .`, no extras, no torch) runs the deployable commands
# `negobs detect`, `localize`, `incline` and `edge` on a model and frames made by the full
# install (.venv, set up by `make test`), shows that a command of an extra says which extra to
# install (exit 6), and prints the base venv's size (goal: under 1 GB).
#   FULL_VENV (default .venv)  BASE_VENV (default build/base-venv, reused when up to date)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
FULL=${FULL_VENV:-.venv}
BASE=${BASE_VENV:-build/base-venv}
PYTHON=${PYTHON:-$(command -v python3.11 || command -v python3)}
export PIP_DISABLE_PIP_VERSION_CHECK=1 MPLBACKEND=Agg
fail() { echo "check-base-install: FAIL: $*" >&2; exit 1; }

bash scripts/system-deps.sh
stamp=$BASE/.negobs-base-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ -n "$(find src -newer "$stamp" -name '*.py' -print -quit)" ]; then
  rm -rf "$BASE"
  start=$(date +%s)
  "$PYTHON" -m venv "$BASE"
  "$BASE/bin/python" -m pip install -q --upgrade pip
  "$BASE/bin/python" -m pip install -q .   # the base distribution: no extras
  echo "base install: $(( $(date +%s) - start )) s"
  touch "$stamp"
fi
for module in torch torchvision albumentations dvc dvclive pycocotools onnx imagehash; do
  if "$BASE/bin/python" -c "import $module" 2>/dev/null; then
    fail "the base install pulled in '$module'"
  fi
done

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# Inputs made by the full install: a small exported detector (the test suite's toy model,
# through negobs.pipeline.export), RGB-D scenes and depth frames from the synthetic generators.
"$FULL/bin/python" - "$work/model.onnx" <<'PY'
import sys
from pathlib import Path

sys.path.insert(0, "tests")
from test_export_toy import export_toy  # noqa: E402

export_toy(Path(sys.argv[1]), size=64)
PY
"$FULL/bin/negobs" synth rgbd --out "$work/rgbd" --count 2 >/dev/null
"$FULL/bin/negobs" synth geometry --out "$work/geo" --width 212 --height 120 >/dev/null

# The deployable commands, in the base venv, outside the project (no params.yaml).
neg="$ROOT/$BASE/bin/negobs"
cd "$work"
"$neg" --help >/dev/null
"$neg" detect rgbd/scene_0000.png --model model.onnx --out detections --conf 0.3
test -s detections/detections.json || fail "detect wrote no detections.json"
"$neg" localize --color rgbd/scene_0000.png --depth rgbd/scene_0000.depth.png \
  --intrinsics rgbd/intrinsics.json --model model.onnx --json localize.json
test -s localize.json || fail "localize wrote no JSON"
read -r ramp curb pitch < <("$ROOT/$BASE/bin/python" - <<'PY'
import json
s = json.load(open("geo/scenes.json"))["scenes"]
ramp = next(x for x in s if x["truth"]["kind"].startswith("ramp"))
curb = next(x for x in s if x["truth"]["kind"] == "curb")
print(ramp["depth"], curb["depth"], ramp["imu"]["pitch_deg"])
PY
)
"$neg" incline "geo/$ramp" --intrinsics geo/intrinsics.json --pitch "$pitch" --json incline.json
"$neg" edge "geo/$curb" --intrinsics geo/intrinsics.json --pitch "$pitch" --json edge.json
test -s incline.json && test -s edge.json || fail "incline/edge wrote no JSON"

# A command of an extra: one line naming the extra, exit 6 (never an ImportError traceback).
set +e
msg=$("$neg" evaluate --model tinyyolo --params "$ROOT/params.yaml" 2>&1)
rc=$?
set -e
[ "$rc" = 6 ] || fail "negobs evaluate in the base install exited $rc, not 6: $msg"
case "$msg" in *"negobs[train]"*) ;; *) fail "no extra named: $msg" ;; esac
echo "missing extra: exit $rc: $msg"

cd "$ROOT"
echo "base venv size: $(du -sh "$BASE" | cut -f1) (goal: under 1 GB; the full .venv: $(du -sh "$FULL/" | cut -f1))"
echo "check-base-install: OK"
