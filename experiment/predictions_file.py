"""The predictions file: ``model/predicted_thresholds.csv`` beside simulated session files.

``experiment simulate`` (and ``analysis.synthetic.simulate``) write, in a
``model/`` folder beside the session files (a sub-folder, so that a glob
``*.csv`` of the session files does not take it in), the 25 % threshold ε̂
(equation 5) that each condition's observer model predicts; ``analyze`` puts
each beside the fitted ε̂25 and its 95 % interval, a recovery check of the
whole chain on simulated data (docs/architecture.md, "File contracts").

One row per (material, object, illumination), sorted; the columns are
:data:`COLUMNS`, written and read by :mod:`stimuli.typed_csv`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

from stimuli.files import atomic_write_text
from stimuli.typed_csv import Column, Table, TableError

#: Where the predictions lie relative to the session files' folder.
PREDICTIONS_FILE = "model/predicted_thresholds.csv"

#: The columns, in file order.
COLUMNS: tuple[Column, ...] = (
    Column("material", str, "condition: material"),
    Column("object", str, "condition: object"),
    Column("illumination", str, "condition: illumination"),
    # NaN or inf where the model's ψ never reaches 25 % within the tested range
    Column("eps_hat", float, "predicted 25 % threshold ε̂ (equation 5), L*", finite=False),
    Column("status", str, "status of ε̂: ok | below | above | extrapolated | undefined"),
    Column("model", str, "the observer model that predicts it"),
)
NAMES = tuple(c.name for c in COLUMNS)


class PredictionsFileError(TableError):
    """A predictions file that cannot be used; the message names file, row and column."""


TABLE = Table(COLUMNS, PredictionsFileError, "predictions file")


def write(out_dir, predictions: Mapping[tuple, tuple], model: str) -> Path:
    """Write ``{(material, object, illumination): (eps_hat, status)}`` of ``model`` to
    ``out_dir/model/predicted_thresholds.csv`` atomically; returns its path."""
    rows = [dict(material=m, object=o, illumination=i, eps_hat=float(value), status=status, model=model)
            for (m, o, i), (value, status) in sorted(predictions.items())]
    return atomic_write_text(Path(out_dir) / PREDICTIONS_FILE, TABLE.text(rows))


def read(path) -> dict:
    """``{(material, object, illumination): (eps_hat, status, model)}`` of a predictions file;
    raises :class:`PredictionsFileError` naming the file, row and column of a problem."""
    return {(r["material"], r["object"], r["illumination"]): (r["eps_hat"], r["status"], r["model"])
            for r in TABLE.read(path)}


def find(session_files) -> list[Path]:
    """The predictions files beside the given session files (one per folder, if any)."""
    out = []
    for d in sorted({Path(p).resolve().parent for p in session_files}):
        f = d / PREDICTIONS_FILE
        if f.is_file():
            out.append(f)
    return out


__all__ = ["PREDICTIONS_FILE", "COLUMNS", "NAMES", "TABLE", "PredictionsFileError", "write", "read", "find"]
