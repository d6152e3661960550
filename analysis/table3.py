"""Table III side by side: scenarios 1 and 2 x {paper gains (Table II), P+d (eqs. (52)–(53)), certified/damped},
with the paper's printed numbers, verdicts on the claims and Figs. 3-10 (PNG + SVG).

    python analysis/table3.py [--quick] [--out analysis/out/table3]
"""

import sys

from teleop_drake.study.cli import part_main

if __name__ == "__main__":
    sys.exit(part_main(("table3",), prog="analysis/table3.py", default_out="analysis/out/table3"))
