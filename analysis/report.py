"""Re-render REPORT.md, the figures and the data files from the runs saved by ``teleop-drake reproduce``
(``runs.pkl``), without simulating again -- e.g. after ``python analysis/table2.py`` wrote Table II.

    python analysis/report.py [--out analysis/out]
"""

import sys

from teleop_drake.study.cli import part_main

if __name__ == "__main__":
    sys.exit(part_main((), prog="analysis/report.py", default_out="analysis/out"))
