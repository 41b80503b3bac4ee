"""``experiment``: run observers through the yes/no trials of Section 6 in a PsychoPy window.

The session runner (randomised trials, 10 s timeout, 2 s pause, per-trial
fsynced CSV rows) is the next stage of the project; until it lands this
command only documents itself and says so.
"""
from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="experiment", description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", metavar="FILE", help="TOML configuration (default: config/default.toml)")
    return ap


def main(argv=None) -> int:
    build_parser().parse_args(argv)
    print("experiment: the session runner is not built yet (see the project's open issues); "
          "nothing was run", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
