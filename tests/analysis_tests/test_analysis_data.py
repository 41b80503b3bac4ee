"""analysis.data: session files are validated and every problem names file, line and column."""
import csv

import numpy as np
import pytest

from analysis.data import DataError, load
from experiment import session_file
from fixtures.analysis import edit_cell, make_study, read_rows, set_column


@pytest.fixture
def study(tmp_path):
    m, files = make_study(tmp_path, observers=3)
    return tmp_path, m, files


def test_good_files_load_columnar(study):
    root, m, files = study
    ds = load(files)
    t = ds.trials
    n_stim = len(read_rows(m))
    assert len(t) == 3 * n_stim and len(ds.files) == 6 and not ds.skipped
    assert set(t.participant) == {"S001", "S002", "S003"}
    assert set(np.unique(t.yes[np.isfinite(t.yes)])) <= {0.0, 1.0}
    assert np.all(t.eps[t.trial_type == "catch"] == 0)
    assert np.all(np.isnan(t.rt[t.timed_out]))
    assert ds.manifest_path.resolve() == m.resolve()          # found through the files' manifest column
    # header exactly as the contract
    assert tuple(read_rows(files[0])[0]) == session_file.NAMES


def test_timeouts_as_missing(tmp_path):
    m, files = make_study(tmp_path, observers=2, timeout_s=2.0)     # many answers slower than 2 s
    ds = load(files, timeouts="missing")
    t = ds.trials
    assert t.timed_out.sum() > 10
    assert np.all(np.isnan(t.yes[t.timed_out])) and np.all(np.isfinite(t.yes[~t.timed_out]))
    assert np.all(load(files).trials.yes[t.timed_out] == 0)


@pytest.mark.parametrize("column, value, needle", [
    ("eps", "abc", "column 'eps': expected a number"),
    ("eps", "-3", "column 'eps': expected a number >= 0"),
    ("trial", "1.5", "column 'trial': expected an integer"),
    ("response", "maybe", "column 'response': expected yes or no"),
    ("trial_type", "warmup", "column 'trial_type'"),
    ("timed_out", "2", "column 'timed_out'"),
    ("stimulus_id", "", "column 'stimulus_id': empty"),
    ("rt", "nan", "column 'rt': expected a finite number"),
    ("participant", "S999", "column 'participant'"),            # changes inside one file
])
def test_bad_value_names_file_row_column(study, column, value, needle):
    root, m, files = study
    edit_cell(files[1], 4, column, value)
    with pytest.raises(DataError) as e:
        load(files)
    msg = str(e.value)
    assert str(files[1]) in msg and "line 5" in msg and needle in msg
    assert "nothing was written" in msg and "--skip-bad" in msg


def test_timed_out_yes_is_an_error(study):
    root, m, files = study
    edit_cell(files[0], 2, "timed_out", "1")
    edit_cell(files[0], 2, "response", "yes")
    with pytest.raises(DataError, match="line 3, column 'response': a timed-out trial"):
        load(files)


def test_header_problems(study):
    root, m, files = study
    text = files[0].read_text().splitlines()
    files[0].write_text("\n".join([text[0].replace("eps,", "epsilon,")] + text[1:]) + "\n")
    with pytest.raises(DataError, match="lacks column.*eps") as e:
        load(files)
    assert "unknown column(s) 'epsilon'" in str(e.value)


def test_duplicate_trials_within_and_across_files(study):
    root, m, files = study
    edit_cell(files[0], 3, "trial", "1")
    with pytest.raises(DataError, match=r"line 4, column 'trial': duplicate trial 1 \(also line 2\)"):
        load(files)
    edit_cell(files[0], 3, "trial", "3")        # undo
    copy = files[2].with_name("copy.csv")
    copy.write_text(files[3].read_text())       # the same participant and session again
    with pytest.raises(DataError, match="duplicate trials") as e:
        load(files + [copy])
    assert f"{copy}: line 2, column 'session'" in str(e.value) and str(files[3]) in str(e.value)
    with pytest.raises(DataError, match="given more than once"):
        load([files[0], files[0]])


def test_unknown_stimulus_and_condition_mismatch(study):
    root, m, files = study
    edit_cell(files[0], 5, "stimulus_id", "nosuch-stimulus")
    edit_cell(files[1], 6, "material", "wool" if read_rows(files[1])[5]["material"] != "wool" else "alu")
    with pytest.raises(DataError) as e:
        load(files)
    msg = str(e.value)
    assert f"{files[0]}: line 6, column 'stimulus_id': 'nosuch-stimulus' is not in" in msg
    assert f"{files[1]}: line 7, column 'material'" in msg


def test_mixed_configurations_minority_is_bad_and_skip_bad(study):
    root, m, files = study
    set_column(files[4], "timeout_s", "5.0")
    with pytest.raises(DataError, match="column 'timeout_s'.*mixed configurations") as e:
        load(files)
    assert str(files[4]) in str(e.value) and str(files[0]) not in str(e.value)
    ds = load(files, skip_bad=True)
    assert len(ds.files) == 5 and [r.path for r in ds.skipped] == [files[4]]
    assert "timeout_s" in ds.skipped[0].message()


def test_manifest_discovery_hash_and_override(study, tmp_path):
    root, m, files = study
    moved = tmp_path / "elsewhere" / "m.csv"
    moved.parent.mkdir()
    moved.write_bytes(m.read_bytes())
    m.unlink()
    with pytest.raises(DataError, match="column 'manifest'.*not found.*--manifest"):
        load(files)
    assert load(files, manifest=moved).manifest_path == moved
    moved.write_text(moved.read_text().replace("alu", "alx"))
    with pytest.raises(DataError, match="manifest_sha256"):
        load(files, manifest=moved)
    with pytest.raises(DataError, match="manifest not found"):
        load(files, manifest=tmp_path / "none.csv")


def test_all_bad_or_none(study):
    root, m, files = study
    with pytest.raises(DataError, match="no session files"):
        load([])
    for f in files:
        f.write_text("x\n")
    with pytest.raises(DataError, match="no usable session file"):
        load(files, skip_bad=True)


def test_runner_catch_trials_reuse_a_reduction_row(study):
    """The runner's catch trials name a reduction row and show its reference twice: identical, ε = 0."""
    root, m, files = study
    rows = read_rows(files[0])
    i = next(j for j, r in enumerate(rows, start=1) if r["pair_kind"] == "reduction")
    edit_cell(files[0], i, "trial_type", "catch")
    edit_cell(files[0], i, "pair_kind", "identical")
    edit_cell(files[0], i, "eps", "0.0")
    ds = load(files)
    t = ds.trials
    assert np.sum((t.trial_type == "catch") & (t.stimulus_id == rows[i - 1]["stimulus_id"])) == 1
    edit_cell(files[0], i, "eps", "6.0")
    with pytest.raises(DataError, match=f"line {i + 1}, column 'pair_kind': a catch trial must be 'identical'"):
        load(files)


def _append_copy(path, row, trial):
    """Row ``row`` (1 = first data row) appended again with a new trial number."""
    rows = read_rows(path)
    copy = dict(rows[row - 1], trial=str(trial))
    with open(path, "a", newline="") as f:
        csv.writer(f, lineterminator="\n").writerow([copy[c] for c in session_file.NAMES])


def test_a_row_copied_with_a_new_trial_number_is_a_duplicate(study):
    root, m, files = study
    rows = read_rows(files[0])
    main = next(i for i, r in enumerate(rows, start=1) if r["trial_type"] == "main")
    _append_copy(files[0], main, len(rows) + 1)
    with pytest.raises(DataError) as e:
        load(files)
    assert (f"{files[0]}: line {len(rows) + 2}, column 'stimulus_id': the same main stimulus "
            f"{rows[main - 1]['stimulus_id']!r} as line {main + 1}") in str(e.value)
    # catch trials may show one stimulus twice, but not at the same onset flip
    rows = read_rows(files[1])
    catch = next(i for i, r in enumerate(rows, start=1) if r["trial_type"] == "catch")
    _append_copy(files[1], catch, len(rows) + 1)
    with pytest.raises(DataError, match=f"line {len(rows) + 2}, column 'stimulus_id': the same catch stimulus "
                                        f".* at the same onset as line {catch + 1}"):
        load(files[1:])


def test_a_file_whose_last_line_lost_its_newline_is_torn(study):
    root, m, files = study
    n = len(read_rows(files[0]))
    files[0].write_bytes(files[0].read_bytes()[:-1])
    with pytest.raises(DataError) as e:
        load(files)
    assert f"{files[0]}: line {n + 1}: a torn last line" in str(e.value) and "--resume" in str(e.value)


def test_files_without_trials_are_left_out_with_a_warning(study, caplog):
    """A run stopped before its first answer leaves the header alone (or less): no trial, no error."""
    root, m, files = study
    header_only = root / "results" / "S009_x_2008-09-01_10h00.00.000.csv"
    header_only.write_text(session_file.HEADER)
    cut = root / "results" / "cut.csv"
    cut.write_text(session_file.HEADER[:25])
    zero = root / "results" / "zero.csv"
    zero.write_bytes(b"")
    ds = load(files + [header_only, cut, zero])
    assert ds.empty == ((header_only, "a header but no data rows"), (cut, "a header cut short"),
                        (zero, "an empty file"))
    assert len(ds.trials) == len(load(files).trials) and not ds.skipped
    with pytest.raises(DataError, match=f"no usable session file\n{header_only}: no trials"):
        load([header_only])
    from analysis.config import AnalysisConfig
    from analysis.pipeline import analyze
    cfg = AnalysisConfig(n_boot=0, workers=1, observer_fits="none")
    with caplog.at_level("WARNING"):
        analyze(files + [header_only], root / "out", cfg, figures=False)
    assert f"left out {header_only}: no trials (a header but no data rows" in caplog.text
    assert f"left out {header_only}" in (root / "out" / "analysis.log").read_text()


def test_files_with_the_old_exp_name_header_are_analysed_with_new_ones(study):
    """``exp_name`` became ``expName`` (PsychoPy's name); older files are read as they are."""
    root, m, files = study
    before = load(files)
    for f in files[::2]:
        f.write_bytes(f.read_bytes().replace(b"expName,", b"exp_name,", 1))
    assert files[0].read_bytes().startswith(b"exp_name,") and files[1].read_bytes().startswith(b"expName,")
    after = load(files)
    assert len(after.trials) == len(before.trials) and not after.skipped
    assert (after.trials.yes == before.trials.yes).all()
