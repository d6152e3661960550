"""The payload experiment of Section 4.2 in simulation (Figs. 13-14): free motion to t = 60 s, then an
80 g payload on the remote tip to t = 140 s, for every controller / gain set.

    python analysis/payload.py [--quick] [--out analysis/out/payload]
"""

import sys

from teleop_drake.study.cli import part_main

if __name__ == "__main__":
    sys.exit(part_main(("payload",), prog="analysis/payload.py", default_out="analysis/out/payload"))
