#!/usr/bin/env bash
# cv2 timings matching benches/filter_geom.rs.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
if [ ! -x "$here/.venv/bin/python" ]; then
  python3 -m venv "$here/.venv"
  "$here/.venv/bin/pip" install --quiet numpy opencv-python-headless
fi
"$here/.venv/bin/python" "$here/filter_geom_cv2.py"
