"""python -m experiments.calibrate_magnet [--out DIR] [--quick]: the magnet calibration.

The same as `donuts calibrate magnet`.
"""

from __future__ import annotations

import sys

from experiments.common import calibrate_command, run_main

if __name__ == "__main__":
    sys.exit(run_main(lambda: calibrate_command("magnet")))
