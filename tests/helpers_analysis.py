"""Shared helpers of the analysis tests: small manifests and simulated session files."""
import csv
from pathlib import Path

from analysis import synthetic as Y

SIG = {"alu": (900.0, 880.0, 72.0), "leather_dark": (225.0, 220.0, 14.4), "wool": (234.0, 225.0, 70.6)}
SCENES = (("sphere", "point"), ("sphere", "grace"), ("bunny", "grace"))


def make_study(root, sig=SIG, scenes=SCENES, eps=(3.0, 6.0, 9.0, 12.0, 15.0, 18.0), observers=5, seed=0,
               catch=True, compression=(), truth=None, spread=0.0, sessions=2, **kw):
    """A manifest under root/stimuli and session files under root/results; returns (manifest, files)."""
    root = Path(root)
    m = root / "stimuli" / "manifest.csv"
    Y.make_manifest(m, sig, scenes, eps, catch=catch, compression=compression)
    truth = truth or Y.pilot_world(sig)
    files = Y.simulate(m, root / "results", truth, n_observers=observers, seed=seed, spread=spread,
                       sessions=sessions, **kw)
    return m, files


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def edit_cell(path, row, column, value):
    """Set one cell (row 1 = first data row) of a CSV file."""
    with open(path, newline="") as f:
        data = list(csv.reader(f))
    data[row][data[0].index(column)] = value
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(data)


def set_column(path, column, value):
    with open(path, newline="") as f:
        data = list(csv.reader(f))
    j = data[0].index(column)
    for r in data[1:]:
        r[j] = value
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(data)
