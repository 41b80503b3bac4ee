"""The notebook entry (analysis.notebook): the trials and tables analyze uses and writes, as DataFrames."""
import math

import numpy as np
import pandas as pd
import pytest

from analysis.config import AnalysisConfig
from analysis.notebook import MANIFEST_COLUMNS, TRIAL_COLUMNS, analysis_frames, trials_frame
from analysis.pipeline import analyze
from fixtures.analysis import make_study, read_rows
from stimuli.manifest import read_manifest

CFG = AnalysisConfig(n_boot=40, workers=1)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("nb")
    m, files = make_study(root, observers=4, spread=0.1)
    res = analyze(files, root / "out", CFG, figures=False)
    return root, m, files, res


def test_one_row_per_trial_with_the_manifest_joined(study):
    root, m, files, res = study
    df = trials_frame(str(root / "results" / "*.csv"))
    total = sum(len(read_rows(f)) for f in files)
    assert len(df) == total == len(res.dataset.trials)
    assert set(TRIAL_COLUMNS) | {"file", "observer"} <= set(df.columns)
    manifest = {r["stimulus_id"]: r for r in read_manifest(m)}
    for _, row in df.sample(20, random_state=0).iterrows():
        mrow = manifest[row["stimulus_id"]]
        for c in MANIFEST_COLUMNS:
            if c in mrow:
                assert row[c] == mrow[c]
        assert row["material"] == mrow["material"]
    # the same answers as the files
    first = read_rows(files[0])
    mine = df[df["file"] == str(files[0])].sort_values("trial")
    assert list(mine["yes"]) == [1.0 if r["response"] == "yes" else 0.0 for r in sorted(first, key=lambda r: int(r["trial"]))]
    assert set(df["observer"]) == {"simulated:weibull"}


def _same(frame_col, csv_col):
    for a, b in zip(frame_col, csv_col):
        if isinstance(a, (list, tuple)):
            a = ";".join(map(str, a))
        missing_a = a is None or a == "" or (isinstance(a, float) and math.isnan(a))   # CSV: an empty cell
        missing_b = isinstance(b, float) and math.isnan(b)
        if missing_a or missing_b:
            assert missing_a and missing_b, (a, b)
        elif isinstance(b, (int, float, np.integer, np.floating)) and not isinstance(a, str):
            assert float(a) == float(b), (a, b)                   # exactly: floats are written with repr
        else:
            assert str(a) == str(b), (a, b)


def test_the_tables_are_the_numbers_analyze_writes(study):
    root, m, files, res = study
    frames = analysis_frames(files, CFG)
    written = {p.stem for p in (root / "out").glob("*.csv")}
    assert set(frames) == written
    for name, df in frames.items():
        csv = pd.read_csv(root / "out" / f"{name}.csv", keep_default_na=True)
        assert list(df.columns) == list(csv.columns) and len(df) == len(csv), name
        for c in df.columns:
            if c != "seconds":                                     # the fit's wall time, not a result
                _same(df[c], csv[c])


def test_glob_that_matches_nothing_and_bad_files_are_clear(tmp_path, study):
    with pytest.raises(FileNotFoundError, match="no session file matches"):
        trials_frame(str(tmp_path / "*.csv"))
    root, m, files, res = study
    bad = tmp_path / "bad.csv"
    bad.write_text(files[0].read_text().replace(",yes,", ",maybe,", 1))
    from analysis.data import DataError
    with pytest.raises(DataError, match="bad.csv"):
        trials_frame([bad])


def test_a_file_without_trials_is_left_out_with_a_warning(tmp_path, study):
    root, m, files, res = study
    empty = tmp_path / "P99_btf_reduction_2026-01-01_10h00.00.000.csv"
    empty.write_text(files[0].read_text().splitlines(keepends=True)[0])     # the header alone
    with pytest.warns(UserWarning, match=r"P99_.*no trials"):
        df = trials_frame([*files, empty])
    assert len(df) == len(res.dataset.trials)
