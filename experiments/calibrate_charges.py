"""python -m experiments.calibrate_charges [--out DIR] [--quick]: the charges calibration.

The same as `donuts calibrate charges`.
"""

from __future__ import annotations

import sys

from experiments.common import calibrate_command, run_main

if __name__ == "__main__":
    sys.exit(run_main(lambda: calibrate_command("charges")))
