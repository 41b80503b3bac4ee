"""The runner's --resume and ``analyze`` read a session file by the same rules, and say the same.

One reader of the contract (:func:`experiment.session_file.check_files`): a file that
``analyze`` refuses is not continued by the runner either, and both name the same line
(the file's own line number, the header being line 1).
"""
from __future__ import annotations

import pytest

from analysis.data import DataError, load
from experiment.config import load_experiment_config
from experiment.run import SessionError, plan_session
from fixtures.experiment import answered_session, make_stimuli, write_config


@pytest.fixture
def study(tmp_path):
    make_stimuli(tmp_path, materials=("alu", "wool"), eps=(3.0, 9.0, 15.0))      # 6 trials in one session
    return load_experiment_config(write_config(tmp_path))


def _both(cfg, path) -> tuple[str, str]:
    with pytest.raises(SessionError) as runner:
        plan_session(cfg, "P01", 1, resume=True)
    with pytest.raises(DataError) as analysis:
        load([path])
    return str(runner.value), str(analysis.value)


def test_runner_and_analyze_name_the_same_line_of_the_file(study):
    path, _ = answered_session(study, "P01", 3)
    lines = path.read_text().splitlines(keepends=True)
    lines[1] = lines[1].replace(",yes,", ",maybe,")               # line 2: the first data row
    path.write_text("".join(lines))
    runner, analysis = _both(study, path)
    want = f"{path}: line 2, column 'response': expected yes or no, got 'maybe'"
    assert want in runner and want in analysis
    assert ",maybe," in path.read_text().splitlines()[2 - 1]      # line 2 is the line an editor shows as 2


def test_a_row_copied_with_a_new_trial_number_is_refused_by_both(study):
    path, plan = answered_session(study, "P01", 3)
    lines = path.read_text().splitlines(keepends=True)
    copy = lines[2].replace(",P01,1,2,", ",P01,1,4,")              # trial 2's row again, as trial 4
    assert copy != lines[2]
    path.write_text("".join(lines) + copy)
    runner, analysis = _both(study, path)
    want = (f"{path}: line 5, column 'stimulus_id': the same main stimulus {plan.trials[1].stimulus_id!r} as "
            f"line 3 (trial 4: a duplicated row with a new trial number?)")
    assert want in runner and want in analysis


def test_rows_of_another_session_in_the_file_are_refused_by_both(study):
    """One session per file: the runner used to skip rows of another participant or session."""
    path, _ = answered_session(study, "P01", 3)
    lines = path.read_text().splitlines(keepends=True)
    lines[3] = lines[3].replace(",P01,1,3,", ",P01,2,3,")
    path.write_text("".join(lines))
    runner, analysis = _both(study, path)
    want = f"{path}: line 4, column 'session': 2 differs from 1 on line 2 (one session per file)"
    assert want in runner and want in analysis
