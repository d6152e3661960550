"""Monte Carlo robustness: N draws (default 200) of the link masses (±10 %) and the random delays,
per controller / gain set; fraction converged, median and 95th percentile of MSE / max error, a plot.

    python analysis/montecarlo.py [--runs N] [--scheduler tcp://HOST:8786] [--workers N]
                                  [--mc-scenario scenario2] [--mc-duration 60] [--out analysis/out/montecarlo]
                                  [--recycle 100] [--fresh]

Each draw is stored in OUT/draws as it finishes; a rerun into the same OUT computes only the missing
draws (--fresh: all again).  Workers are replaced every --recycle runs (bounded memory; docs/studies.md).
"""

import sys

from teleop_drake.study.cli import part_main

if __name__ == "__main__":
    sys.exit(part_main(("montecarlo",), prog="analysis/montecarlo.py", default_out="analysis/out/montecarlo"))
