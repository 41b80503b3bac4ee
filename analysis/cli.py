"""``analyze``: Weibull fits, 25 % thresholds, correlations and the scaling s (Sections 6–8).

The analysis stage is built after the experiment runner; until it lands this
command only documents itself and says so.
"""
from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="analyze", description=__doc__.split("\n\n")[0])
    ap.add_argument("results", nargs="*", metavar="CSV", help="results/*.csv files of the experiment")
    return ap


def main(argv=None) -> int:
    build_parser().parse_args(argv)
    print("analyze: the analysis stage is not built yet (see the project's open issues); "
          "nothing was analysed", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
