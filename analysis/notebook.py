"""The analysis as pandas DataFrames, for Jupyter: the same trials and numbers ``analyze`` uses and writes.

::

    from analysis.notebook import trials_frame, analysis_frames
    trials = trials_frame("results/*.csv")                # one row per trial, the manifest's columns joined
    trials.groupby(["material", "eps"]).yes.mean()
    tables = analysis_frames("results/*.csv", n_boot=200)
    tables["thresholds"].query("p == 0.25")

Both read the session files through :func:`analysis.data.load`, with every check
``analyze`` makes (a bad file raises :class:`analysis.data.DataError` naming file,
row and column), and :func:`analysis_frames` runs :func:`analysis.pipeline.compute`,
so its tables hold exactly the values ``analyze`` writes to ``thresholds.csv``,
``fits.csv``, ... (there rounded to nothing: floats are written with ``repr``).
Nothing is written to disk.
"""
from __future__ import annotations

import dataclasses
import glob
import warnings
from pathlib import Path

from analysis import data as D
from analysis.config import AnalysisConfig, load_analysis_config
from analysis.pipeline import compute, table_rows

#: Columns of :func:`trials_frame` taken from the session files (one per trial).
TRIAL_COLUMNS = ("participant", "session", "trial", "trial_type", "stimulus_id", "pair_kind", "material",
                 "object", "illumination", "eps", "yes", "rt", "timed_out")

#: Columns of the stimuli manifest joined to each trial by ``stimulus_id`` (those it has).
MANIFEST_COLUMNS = ("sigma1", "sigma2", "sigma3", "k", "n_images", "exposure", "reference_png", "test_png")


def _paths(paths) -> list[Path]:
    """Files from a path, a glob pattern (``"results/*.csv"``) or a list of either."""
    items = [paths] if isinstance(paths, (str, Path)) else list(paths)
    out: list[Path] = []
    for p in items:
        hits = sorted(glob.glob(str(p))) if any(c in str(p) for c in "*?[") else [str(p)]
        if not hits:
            raise FileNotFoundError(f"no session file matches {p}")
        out += [Path(h) for h in hits]
    return out


def _pandas():
    import pandas as pd
    return pd


def trials_frame(paths, manifest=None, timeouts: str = "no"):
    """The validated trials of a set of session files as one tidy DataFrame.

    Parameters
    ----------
    paths : str, Path or list of them
        Session files, or glob patterns of them.
    manifest : str or Path, optional
        The stimuli manifest (default: the one the files name).
    timeouts : {"no", "missing"}
        A timed-out trial counts as "no" (the paper, Section 6) or has ``yes`` NaN.

    Returns
    -------
    pandas.DataFrame
        One row per trial: :data:`TRIAL_COLUMNS` (``yes`` 1.0 / 0.0 / NaN, ``rt`` in s),
        ``file`` (the session file), the observer kind (``observer``) and the manifest's
        :data:`MANIFEST_COLUMNS` of the trial's stimulus.  Practice trials included
        (``trial_type`` "practice"); ``analyze`` leaves them out of its fits.
    """
    pd = _pandas()
    ds = D.load(_paths(paths), manifest, False, timeouts)
    for path, why in ds.empty:                 # as analyze does: left out, and said
        warnings.warn(f"{path}: no trials ({why}); left out", stacklevel=2)
    t = ds.trials
    df = pd.DataFrame({c: getattr(t, c) for c in TRIAL_COLUMNS})
    df["file"] = [str(ds.files[i].path) for i in t.file]
    df["observer"] = df["participant"].map({p: info.get("observer", "") for p, info in ds.participants.items()})
    by_id = ds.manifest_by_id
    cols = [c for c in MANIFEST_COLUMNS if ds.manifest and c in ds.manifest[0]]
    extra = pd.DataFrame([{c: by_id[s].get(c) for c in cols} for s in df["stimulus_id"]], index=df.index,
                         columns=cols)
    return pd.concat([df, extra], axis=1)


def analysis_frames(paths, cfg: AnalysisConfig | str | Path | None = None, manifest=None,
                    n_boot: int | None = None, progress: bool = False) -> dict:
    """The fit and threshold tables of ``analyze`` as DataFrames, computed in memory.

    Parameters
    ----------
    paths : str, Path or list of them
        Session files, or glob patterns of them.
    cfg : AnalysisConfig, str or Path, optional
        The analysis settings, or a TOML file with an ``[analysis]`` table
        (default ``config/analysis.toml``).
    manifest : str or Path, optional
        The stimuli manifest (default: the one the files name).
    n_boot : int, optional
        Bootstrap refits per fit (overrides the config; fewer is quicker to explore).
    progress : bool
        Show a progress bar over the fits.

    Returns
    -------
    dict of str to pandas.DataFrame
        Keyed by the CSV's name without ``.csv``: ``thresholds``, ``fits``,
        ``table3``, ``observers`` and, where ``analyze`` writes them,
        ``observer_fits``, ``observer_spread``, ``correlations``, ``scaling``,
        ``validation``, ``compression``, ``predicted``.
    """
    pd = _pandas()
    if not isinstance(cfg, AnalysisConfig):
        cfg = load_analysis_config(cfg)
    if n_boot is not None:
        cfg = dataclasses.replace(cfg, n_boot=int(n_boot))
    res = compute(_paths(paths), cfg, manifest, progress=progress)
    return {name.removesuffix(".csv"): pd.DataFrame(list(rows), columns=cols)
            for name, (rows, cols) in table_rows(res, cfg).items()}


__all__ = ["TRIAL_COLUMNS", "MANIFEST_COLUMNS", "trials_frame", "analysis_frames"]
