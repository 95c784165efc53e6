#!/usr/bin/env bash
# Regenerates tests/data/geom/*.f32 (cv2 references for resize/pyramid tests).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
if [ ! -x "$here/.venv/bin/python" ]; then
  python3 -m venv "$here/.venv"
  "$here/.venv/bin/pip" install --quiet numpy opencv-python-headless
fi
"$here/.venv/bin/python" "$here/gen_geom_fixtures.py" "$here/../tests/data/geom"
