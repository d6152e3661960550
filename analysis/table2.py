"""Table II side by side: every judge of the paper's and the synthesised gain sets (see
``teleop_drake.study.table2``).

    python analysis/table2.py [--out analysis/out/table2] [--quick] [--no-sim] [--no-plots]
"""

import sys

from teleop_drake.study.table2 import main

if __name__ == "__main__":
    sys.exit(main())
