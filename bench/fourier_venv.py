"""Re-executes the calling script inside bench/.venv (created on first use with the peers).

Set BENCH_PYTHON to an existing interpreter that already has numpy, scipy, scikit-image,
PyWavelets and imageio to skip the venv.
"""
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
VENV = os.path.join(HERE, ".venv")
PACKAGES = ["numpy", "scipy", "scikit-image", "PyWavelets", "imageio"]


def ensure():
    if os.environ.get("FOURIER_VENV_ACTIVE"):
        return
    py = os.environ.get("BENCH_PYTHON")
    if not py:
        py = os.path.join(VENV, "bin", "python")
        if not os.path.exists(py):
            subprocess.check_call([sys.executable, "-m", "venv", VENV])
            subprocess.check_call([py, "-m", "pip", "install", "-q", *PACKAGES])
    os.environ["FOURIER_VENV_ACTIVE"] = "1"
    os.execv(py, [py] + sys.argv)
