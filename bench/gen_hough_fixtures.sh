#!/usr/bin/env bash
# Regenerates tests/data/hough/ cv2 peer fixtures. Usage: bench/gen_hough_fixtures.sh [SAMPLES_DIR]
# SAMPLES_DIR holds OpenCV's samples/data images (default /work/shared/data/opencv-test-images).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
src="${1:-/work/shared/data/opencv-test-images}"
if [ ! -x "$here/.venv/bin/python" ]; then
  python3 -m venv "$here/.venv"
  "$here/.venv/bin/pip" install --quiet numpy opencv-python-headless
fi
"$here/.venv/bin/python" "$here/gen_hough_fixtures.py" "$src" "$here/../tests/data/hough"
cp "$src/smarties.png" "$here/../tests/data/hough/smarties.png"
