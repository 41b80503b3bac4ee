"""The adaptive design: QUEST+ over an ε grid (experiment.adaptive), its schedule, replay and simulation."""
from __future__ import annotations

import numpy as np
import pytest

from experiment.adaptive import (AdaptiveRun, BatchPosterior, ParamGrid, QuestPlusPosterior, likelihood_yes,
                                 log_prior_from_counts)
from experiment.config import load_experiment_config
from experiment.run import SessionError, plan_session, simulate_sessions
from experiment.schedule import build_adaptive_schedule, condition_of, session_trials
from experiment.session_file import SessionFile, read_rows, session_files
from stimuli.manifest import read_manifest
from fixtures.experiment import make_stimuli, write_config

SMALL = ParamGrid.geometric(1.0, 30.0, 7, [1.5, 3.0], [0.02, 0.1], [0.01, 0.05])
LEVELS = [2.0, 4.0, 6.0, 9.0, 13.0, 18.0]


def test_questplus_own_weibull_is_the_projects_psi():
    """questplus's linear-scale Weibull, which our ψ (equations 3-4) replaces in its table, is the same function."""
    q = QuestPlusPosterior(LEVELS, SMALL)
    assert q.qp.likelihoods.dims == q.questplus_likelihoods.dims
    np.testing.assert_allclose(q.qp.likelihoods.values, q.questplus_likelihoods.values, rtol=0, atol=1e-14)
    yes = likelihood_yes(LEVELS, SMALL)
    assert yes.shape == (len(LEVELS),) + SMALL.shape and np.all((yes > 0) & (yes < 1))


def test_vectorised_update_and_choice_equal_questplus():
    """BatchPosterior (the benchmark's) against questplus: the same posterior, expected entropies and
    chosen ε at every step, for posteriors that receive different answers (catch trials included)."""
    rng = np.random.default_rng(3)
    n = 4
    batch = BatchPosterior(n, LEVELS, SMALL)
    ref = [QuestPlusPosterior(LEVELS, SMALL) for _ in range(n)]
    for step in range(14):
        eh = batch.expected_entropy()
        chosen = batch.next_eps()
        for k in range(n):
            np.testing.assert_allclose(eh[k], ref[k].expected_entropy(), rtol=1e-10, atol=1e-12)
            assert chosen[k] == ref[k].next_eps()
        eps = np.where(np.arange(n) == step % n, 0.0, chosen) if step % 3 == 2 else chosen   # some catch trials
        yes = rng.random(n) < 0.5
        batch.update(np.arange(n), eps, yes)
        for k in range(n):
            ref[k].update(float(eps[k]), "yes" if yes[k] else "no")
            np.testing.assert_allclose(batch.P[k], ref[k].posterior().ravel(), rtol=1e-10, atol=1e-15)
    assert len({tuple(p) for p in np.round(batch.P, 12)}) == n          # the answers did differ
    with pytest.raises(ValueError, match="no level"):
        batch.update([0], [5.0], [True])
    # the posterior concentrates: after "no" at every level the mass sits at large alpha
    b = BatchPosterior(1, LEVELS, SMALL)
    for e in LEVELS * 3:
        b.update([0], [e], [False])
    marg = b.P[0].reshape(SMALL.shape).sum(axis=(1, 2, 3))
    assert np.argmax(marg) == len(SMALL.alpha) - 1


def _rows(tmp_path, materials=("alu", "wool"), eps=(2.0, 4.0, 6.0, 9.0)):
    return read_manifest(make_stimuli(tmp_path, materials=materials, eps=eps))


def test_adaptive_schedule_shares_the_budget_and_is_seeded(tmp_path):
    rows = _rows(tmp_path, materials=("alu", "wool", "corduroy"))
    trials = build_adaptive_schedule(rows, "P01", 2, 11, trials_per_observer=8, catch_per_condition=2,
                                     practice_trials=1)
    main = [t for t in trials if t.trial_type == "main"]
    per = {}
    for t in main:
        assert t.open and np.isnan(t.eps) and t.stimulus_id == ""
        per[condition_of(t.row)] = per.get(condition_of(t.row), 0) + 1
    assert sorted(per.values()) == [2, 3, 3] and sum(per.values()) == 8      # 8 over 3 conditions
    catch = [t for t in trials if t.trial_type == "catch"]
    assert len(catch) == 6 and all(t.eps == 0 and t.left_png == t.right_png for t in catch)
    assert [t.trial_type for t in session_trials(trials, 1)][0] == "practice"
    for s in (1, 2):                                 # sides balanced within each session
        sides = [t.full_side for t in session_trials(trials, s) if t.trial_type == "main"]
        assert abs(sides.count("left") - sides.count("right")) <= 1
    again = build_adaptive_schedule(list(reversed(rows)), "P01", 2, 11, 8, 2, 1)
    assert [(t.key, condition_of(t.row)) for t in again] == [(t.key, condition_of(t.row)) for t in trials]
    other = build_adaptive_schedule(rows, "P01", 2, 12, 8, 2, 1)
    assert [t.key for t in other] != [t.key for t in trials]


def _answer(t, alpha=5.0):
    """A deterministic observer: yes from ε >= alpha on."""
    return "yes" if t.eps >= alpha else "no"


def test_replay_rebuilds_the_exact_posteriors_and_refuses_another_history(tmp_path):
    rows = _rows(tmp_path)
    trials = build_adaptive_schedule(rows, "P01", 1, 5, trials_per_observer=10, catch_per_condition=1)
    live = AdaptiveRun(rows, SMALL)
    answered = []
    for t in trials:
        t = live.choose(t)
        r = dict(session=t.session, trial=t.trial, trial_type=t.trial_type, full_side=t.full_side,
                 stimulus_id=t.stimulus_id, eps=t.eps, response=_answer(t))
        live.observe(t, r["response"])
        answered.append(r)
    assert len({r["eps"] for r in answered if r["trial_type"] == "main"}) > 1          # it adapted
    again = AdaptiveRun(rows, SMALL)
    assert again.replay(trials, answered[:7]) == []
    rest = AdaptiveRun(rows, SMALL)
    assert rest.replay(trials, answered) == []
    for cond, post in live.posteriors.items():
        np.testing.assert_array_equal(rest.posteriors[cond].posterior(), post.posterior())
    # the continuation after a replay of the first 7 answers is the live run's
    for t, r in zip(trials[7:], answered[7:]):
        t = again.choose(t)
        assert t.stimulus_id == r["stimulus_id"]
        again.observe(t, r["response"])
    # a row whose eps QUEST+ would not have chosen is refused, naming the trial
    k = next(i for i, r in enumerate(answered) if r["trial_type"] == "main")
    cond_rows = [m for m in rows if m["stimulus_id"] != answered[k]["stimulus_id"] and m["material"] ==
                 next(t for t in trials if t.trial == answered[k]["trial"]).row["material"]]
    bad = [dict(r) for r in answered]
    bad[k].update(stimulus_id=cond_rows[0]["stimulus_id"], eps=cond_rows[0]["eps"])
    problems = AdaptiveRun(rows, SMALL).replay(trials, bad)
    assert len(problems) == 1 and f"trial {answered[k]['trial']}:" in problems[0] and "QUEST+ chooses" in problems[0]


@pytest.fixture
def adaptive_study(tmp_path):
    make_stimuli(tmp_path, materials=("alu", "wool"), eps=(2.0, 4.0, 6.0, 9.0, 13.0))
    cfg = write_config(tmp_path, experiment={"sessions": 2, "design": "adaptive", "trials_per_observer": 12,
                                             "catch_per_condition": 1},
                       adaptive={"alpha_n": 8, "beta": [2.0, 4.0], "gamma": [0.02, 0.1], "lam": [0.02]},
                       simulate={"alpha": 6.0, "alpha_spread": 0.0})
    return tmp_path, cfg


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in ("date", "python_version", "app_version")} for r in rows]


def test_simulated_adaptive_sessions_are_deterministic_and_analysed(adaptive_study):
    root, cfg_path = adaptive_study
    cfg = load_experiment_config(cfg_path)
    a = simulate_sessions(cfg, 2, "weibull", 7, root / "a", "sim")
    b = simulate_sessions(cfg, 2, "weibull", 7, root / "b", "sim")
    assert len(a) == 4
    ra, rb = [_strip(read_rows(p)) for p in a], [_strip(read_rows(p)) for p in b]
    assert ra == rb                                       # the same seed: the same run
    # sim02 started from sim01's answers (the pooled prior), as the files beside them say
    from experiment.run import prior_filename, read_prior_file
    pa, pb = (read_prior_file(root / d / prior_filename("sim02", "test")) for d in ("a", "b"))
    assert pa == pb and sum(n for c in pa.values() for _, n in c.values()) == 12 + 2
    assert read_prior_file(root / "a" / prior_filename("sim01", "test")) == {}
    rows = [r for f in ra for r in f]
    assert {r["design"] for r in rows} == {"adaptive"}
    main = [r for r in rows if r["trial_type"] == "main"]
    assert len(main) == 2 * 12 and sum(r["trial_type"] == "catch" for r in rows) == 2 * 2
    # repeated main stimuli are allowed in an adaptive file, and analyze reads the sessions
    from analysis.data import load
    data = load(a)
    assert len(data.trials) == len(rows) and set(data.trials.eps[data.trials.trial_type == "main"]) <= {
        2.0, 4.0, 6.0, 9.0, 13.0}


def test_resume_replays_the_rows_and_continues_as_the_uninterrupted_run(adaptive_study):
    """A killed adaptive session: --resume rebuilds the posteriors from its rows (and session 2 from
    session 1's), and the trials shown next are those an uninterrupted run with the same answers shows."""
    from datetime import datetime
    from experiment.adaptive import ParamGrid
    from experiment.run import _constant_fields, _trial_fields
    from experiment.schedule import schedule_for
    root, cfg_path = adaptive_study
    cfg = load_experiment_config(cfg_path)
    rows = read_manifest(root / "manifest.csv")
    plan = plan_session(cfg, "P01", 1, resume=False)
    assert plan.adaptive is not None and all(t.open for t in plan.todo if t.trial_type == "main")
    uninterrupted = AdaptiveRun(rows, ParamGrid.from_config(cfg.adaptive))
    full = []
    for t in schedule_for(rows, "P01", plan.seed, cfg.experiment):   # sessions 1 and 2, in order
        t = uninterrupted.choose(t)
        full.append((t.session, t.trial, t.stimulus_id))
        uninterrupted.observe(t, _answer(t))
    const = _constant_fields(cfg, plan, "2026-05-01T10:00:00.000+00:00", "human")

    def answer(plan, f, k0, n=None):
        for k, t in enumerate(plan.todo[:n]):
            t = plan.adaptive.choose(t)
            assert (t.session, t.trial, t.stimulus_id) == full[k0 + k]
            f.append(dict(const, **_trial_fields(t), response=_answer(t), rt=0.5, timed_out=0, onset=1.0 + k0 + k,
                          pause_s=2.0))
            plan.adaptive.observe(t, _answer(t))

    with SessionFile.create(cfg.results_path, "P01", "test", datetime(2026, 5, 1)) as f:
        answer(plan, f, 0, 4)                                          # then a kill
    with pytest.raises(SessionError, match="session 1 has 4 of its"):
        plan_session(cfg, "P01", 2, resume=False)                      # the sessions run in order
    resumed = plan_session(cfg, "P01", 1, resume=True, log=lambda m: None)
    assert [r["trial"] for r in resumed.previous] == [1, 2, 3, 4]
    with SessionFile.open_append(resumed.file) as f:
        answer(resumed, f, 4)
    n1 = len(resumed.trials)
    s2 = plan_session(cfg, "P01", 2, resume=False)                     # continues session 1's posteriors
    for k, t in enumerate(s2.todo):
        t = s2.adaptive.choose(t)
        assert (t.session, t.trial, t.stimulus_id) == full[n1 + k]
        s2.adaptive.observe(t, _answer(t))
    # a row that QUEST+ would not have chosen: the resume is refused, naming the trial
    got = read_rows(resumed.file)
    k = next(i for i, r in enumerate(got) if r["trial_type"] == "main")
    row = got[k]
    other = next(m for m in rows if m["material"] == row["material"] and m["stimulus_id"] != row["stimulus_id"])
    lines = resumed.file.read_text().splitlines(keepends=True)
    lines[k + 1] = lines[k + 1].replace(row["stimulus_id"], other["stimulus_id"]).replace(
        f",{row['eps']!r},", f",{other['eps']!r},")
    resumed.file.write_text("".join(lines))
    with pytest.raises(SessionError, match=f"trial {row['trial']}: .* QUEST\\+ chooses"):
        plan_session(cfg, "P01", 1, resume=True, log=lambda m: None)
    assert session_files(cfg.results_path, "P01", "test") == [resumed.file]


def test_analyze_reports_the_design_of_each_session_and_the_eps_chosen(adaptive_study):
    """The analysis fits adaptive sessions like constant ones; the report names each session's design
    and lists, per condition and observer, the eps sequence QUEST+ chose."""
    from analysis.config import AnalysisConfig
    from analysis.pipeline import analyze
    from analysis.tables import eps_sequence_rows
    root, cfg_path = adaptive_study
    cfg = load_experiment_config(cfg_path)
    paths = simulate_sessions(cfg, 3, "weibull", 2, root / "sim", "sim")
    res = analyze(paths, root / "report", AnalysisConfig(n_boot=20, workers=1), figures=False)
    html = res.report.read_text()
    assert "Sessions and their design" in html and html.count(">adaptive<") == 6
    seqs = eps_sequence_rows(res.dataset.trials)
    assert len(seqs) == 3 * 2 and sum(r["n"] for r in seqs) == 3 * 12
    shown = [r for f in paths for r in read_rows(f) if r["trial_type"] == "main"]
    first = sorted((r for r in shown if r["participant"] == "sim01" and r["material"] == "alu"),
                   key=lambda r: (r["session"], r["trial"]))
    row = next(r for r in seqs if r["participant"] == "sim01" and r["material"] == "alu")
    assert row["eps_sequence"] == " ".join(f"{r['eps']:g}" for r in first)
    assert row["eps_sequence"] in html
    fitted = [r for r in res.records if r.group.level == "condition" and r.ok]
    assert {(r.group.material, r.group.object, r.group.illumination) for r in fitted} == {
        (r["material"], r["object"], r["illumination"]) for r in shown}


def test_the_commands_check_and_simulate_an_adaptive_study(adaptive_study, capsys):
    from experiment import cli
    root, cfg_path = adaptive_study
    assert cli.main(["check", "--config", str(cfg_path)]) == 0
    assert "adaptive design, 2 session(s) of about 7 trials" in capsys.readouterr().out   # (12 + 2 catch) / 2
    assert cli.main(["check", "--config", str(cfg_path), "--participant", "P01", "--session", "1"]) == 0
    assert cli.main(["simulate", "--config", str(cfg_path), "--participants", "2", "--out", str(root / "s")]) == 0
    files = sorted((root / "s").glob("sim*.csv"))
    assert len(files) == 4 and all(r["design"] == "adaptive" for f in files for r in read_rows(f))


def test_image_observers_answer_adaptive_sessions(tmp_path):
    """``--model image`` in the adaptive design: the observers look at the pair QUEST+ chose."""
    from pathlib import Path
    from experiment import cli
    from fixtures.pairs import write_synthetic_manifest
    manifest = write_synthetic_manifest(tmp_path / "stim", size=40, materials=["cloth"], objects=["sphere"],
                                        eps=(2.0, 4.0, 8.0, 16.0), catch=False)
    obs = tmp_path / "config" / "observer.toml"
    obs.parent.mkdir(parents=True, exist_ok=True)
    text = (Path(__file__).resolve().parents[2] / "config" / "observer.toml").read_text()
    obs.write_text(text.replace('cache_dir = "cache/difference"', f'cache_dir = "{tmp_path / "diffcache"}"'))
    cfg = write_config(tmp_path, manifest=str(manifest), experiment={"design": "adaptive", "trials_per_observer": 4},
                       adaptive={"alpha_n": 8, "beta": [2.0], "gamma": [0.05], "lam": [0.02]},
                       simulate={"observer_config": str(obs)})
    assert cli.main(["simulate", "--config", str(cfg), "--model", "image", "--participants", "3"]) == 0
    rows = [r for f in sorted((tmp_path / "results" / "simulated").glob("*.csv")) for r in read_rows(f)]
    assert len(rows) == 3 * 4 and {r["observer"] for r in rows} == {"simulated:image"}
    assert {r["design"] for r in rows} == {"adaptive"} and {r["eps"] for r in rows} <= {2.0, 4.0, 8.0, 16.0}
    # the files replay: every eps is QUEST+'s choice from the image observer's answers before it
    mrows = read_manifest(manifest)
    from experiment.schedule import schedule_for
    ecfg = load_experiment_config(cfg)
    from experiment.run import make_adaptive_run, prior_filename, read_prior_file
    for pid in sorted({r["participant"] for r in rows}):
        mine = sorted((r for r in rows if r["participant"] == pid), key=lambda r: r["trial"])
        sched = schedule_for(mrows, pid, mine[0]["schedule_seed"], ecfg.experiment)
        # (from the pooled prior of the observers before it, kept beside the files)
        prior = read_prior_file(tmp_path / "results" / "simulated" / prior_filename(pid, ecfg.experiment.name))
        assert sum(n for c in prior.values() for _, n in c.values()) == 4 * (int(pid[-1]) - 1)
        assert make_adaptive_run(ecfg, mrows, prior).replay(sched, mine) == []


def test_a_participant_cannot_switch_design_between_sessions(adaptive_study):
    """The design and its grid are part of the schedule's seed: session 2 of another design is refused."""
    from fixtures.experiment import answered_session
    root, _ = adaptive_study
    constant = load_experiment_config(write_config(root, experiment={"sessions": 2}))
    answered_session(constant, "P02", 1)
    adaptive = load_experiment_config(write_config(root, experiment={"sessions": 2, "design": "adaptive"}))
    with pytest.raises(SessionError, match="another schedule.*design"):
        plan_session(adaptive, "P02", 2, resume=False)


def _brute_threshold_variance(P, levels, grid):
    """The threshold target by its definition, one grid point and answer at a time: for each level, each
    answer's posterior by Bayes' rule and the variance of log eps25 under it (eps25 of each grid point from
    experiment.psychometric.threshold), weighted by the answer's predictive probability."""
    from experiment.psychometric import psi, threshold
    pts = [(a, b, g, lam) for a in grid.alpha for b in grid.beta for g in grid.gamma for lam in grid.lam]
    t = [np.log(threshold(0.25, *q).value) for q in pts]
    out = []
    for e in levels:
        total = 0.0
        for yes in (True, False):
            w = [P[i] * (psi(e, *q) if yes else 1 - psi(e, *q)) for i, q in enumerate(pts)]
            p = sum(w)
            mean = sum(wi * ti for wi, ti in zip(w, t)) / p
            total += p * sum(wi * (ti - mean) ** 2 for wi, ti in zip(w, t)) / p
        out.append(total)
    return np.array(out)


def test_threshold_target_equals_a_brute_force_reference():
    """The threshold target (expected posterior variance of log eps25 after one more answer) of BatchPosterior
    and of QuestPlusPosterior against the plain computation, from a pooled prior and along answers; the
    choice is the level of least expected variance."""
    grid = ParamGrid.geometric(1.0, 30.0, 5, [1.5, 3.0], [0.02, 0.1], [0.01, 0.05])
    lp = log_prior_from_counts({0.0: (1, 4), 4.0: (2, 6), 9.0: (5, 6)}, LEVELS, grid)
    batch = BatchPosterior(2, LEVELS, grid, log_prior=lp)
    ref = QuestPlusPosterior(LEVELS, grid, log_prior=lp)
    assert batch.target == ref.target == "threshold"
    rng = np.random.default_rng(1)
    for step in range(6):
        want = _brute_threshold_variance(ref.posterior().ravel(), LEVELS, grid)
        np.testing.assert_allclose(batch.expected_threshold_variance()[0], want, rtol=1e-9)
        np.testing.assert_allclose(ref.expected_threshold_variance(), want, rtol=1e-9)
        assert batch.next_eps()[0] == ref.next_eps() == LEVELS[int(np.argmin(want))]
        eps, yes = (0.0 if step == 3 else ref.next_eps()), bool(rng.random() < 0.5)
        batch.update([0, 1], [eps, eps], [yes, yes])
        ref.update(eps, "yes" if yes else "no")
        np.testing.assert_allclose(batch.P[0], ref.posterior().ravel(), rtol=1e-10, atol=1e-15)
    # the entropy target is questplus's own rule, also from a prior
    e_batch = BatchPosterior(1, LEVELS, grid, target="entropy", log_prior=lp)
    e_ref = QuestPlusPosterior(LEVELS, grid, target="entropy", log_prior=lp)
    np.testing.assert_allclose(e_batch.expected_entropy()[0], e_ref.expected_entropy(), rtol=1e-10)
    assert e_batch.next_eps()[0] == e_ref.next_eps()
    with pytest.raises(ValueError, match="target must be one of"):
        BatchPosterior(1, LEVELS, grid, target="variance")
    with pytest.raises(ValueError, match="gamma < 0.25"):
        BatchPosterior(1, LEVELS, ParamGrid.geometric(1.0, 30.0, 5, [2.0], [0.3], [0.01]))


def test_pooled_prior_is_the_posterior_of_the_earlier_answers():
    """log_prior_from_counts: a posterior started at the earlier observers' counts is the uniform one
    updated with their answers one by one (any order); weight w is their likelihood to the power w."""
    answers = [(4.0, True), (4.0, False), (9.0, True), (0.0, False), (2.0, False), (9.0, True)]
    b = BatchPosterior(1, LEVELS, SMALL)
    counts = {}
    for e, yes in answers:
        b.update([0], [e], [yes])
        k, n = counts.get(e, (0, 0))
        counts[e] = (k + yes, n + 1)
    pooled = BatchPosterior(1, LEVELS, SMALL, log_prior=log_prior_from_counts(counts, LEVELS, SMALL))
    np.testing.assert_allclose(pooled.P[0], b.P[0], rtol=1e-10)
    half = BatchPosterior(1, LEVELS, SMALL, log_prior=log_prior_from_counts(counts, LEVELS, SMALL, 0.5))
    np.testing.assert_allclose(half.P[0], np.sqrt(b.P[0]) / np.sqrt(b.P[0]).sum(), rtol=1e-10)
    assert np.all(log_prior_from_counts({}, LEVELS, SMALL) == 0)
    with pytest.raises(ValueError, match="no level"):
        log_prior_from_counts({5.0: (1, 2)}, LEVELS, SMALL)
    b.reset([0])                                                      # back to the uniform prior
    np.testing.assert_array_equal(b.P[0], np.full(SMALL.size, 1 / SMALL.size))


def test_the_runner_keeps_the_pooled_prior_of_a_participants_first_answer(adaptive_study):
    """[adaptive] prior = "pooled": a new participant's posteriors start at the other participants' answers
    in the results folder, snapshot in {participant}_{name}_prior.json when the first session is planned;
    a resume replays that snapshot, whatever was added since (as the next session does: the resume test
    above), and refuses without it."""
    from datetime import datetime
    from experiment.run import (_constant_fields, _trial_fields, make_adaptive_run, prior_filename,
                                read_prior_file)
    from experiment.schedule import schedule_for
    root, cfg_path = adaptive_study
    cfg = load_experiment_config(cfg_path)
    assert cfg.adaptive.prior == "pooled" and cfg.adaptive.target == "threshold"
    rows = read_manifest(root / "manifest.csv")
    simulate_sessions(cfg, 2, "weibull", 3, cfg.results_path, "Q")        # two earlier participants
    earlier = [r for f in sorted(cfg.results_path.glob("Q*.csv")) for r in read_rows(f)]
    assert len(earlier) == 2 * (12 + 2)
    prior_path = cfg.results_path / prior_filename("P01", "test")
    plan_session(cfg, "P01", 1, resume=False, dry_run=True, log=lambda m: None)
    assert not prior_path.exists()                                       # a dry run writes nothing
    said = []
    plan = plan_session(cfg, "P01", 1, resume=False, log=said.append)
    assert "28 answers of 4 other session file(s)" in said[0]
    counts = read_prior_file(prior_path)
    assert sum(n for c in counts.values() for _, n in c.values()) == 28
    assert sum(k for c in counts.values() for k, _ in c.values()) == sum(r["response"] == "yes" for r in earlier)
    # the uninterrupted run from that prior, with the same answers
    uninterrupted = make_adaptive_run(cfg, rows, counts)
    full = []
    for t in schedule_for(rows, "P01", plan.seed, cfg.experiment):
        t = uninterrupted.choose(t)
        full.append((t.session, t.trial, t.stimulus_id))
        uninterrupted.observe(t, _answer(t))
    assert full != [(t.session, t.trial, t.stimulus_id) for t in
                    _chosen(make_adaptive_run(cfg, rows, None), schedule_for(rows, "P01", plan.seed, cfg.experiment))]
    const = _constant_fields(cfg, plan, "2026-05-01T10:00:00.000+00:00", "human")
    with SessionFile.create(cfg.results_path, "P01", "test", datetime(2026, 5, 1)) as f:
        for k, t in enumerate(plan.todo[:5]):
            t = plan.adaptive.choose(t)
            assert (t.session, t.trial, t.stimulus_id) == full[k]
            f.append(dict(const, **_trial_fields(t), response=_answer(t), rt=0.5, timed_out=0, onset=1.0 + k,
                          pause_s=2.0))
            plan.adaptive.observe(t, _answer(t))
    simulate_sessions(cfg, 1, "weibull", 4, cfg.results_path, "R")        # a participant after P01's start
    resumed = plan_session(cfg, "P01", 1, resume=True, log=lambda m: None)
    assert read_prior_file(prior_path) == counts                          # the snapshot, not recomputed
    for k, t in enumerate(resumed.todo):
        t = resumed.adaptive.choose(t)
        assert (t.session, t.trial, t.stimulus_id) == full[5 + k]
        resumed.adaptive.observe(t, _answer(t))
    prior_path.unlink()
    with pytest.raises(SessionError, match="no P01_test_prior.json"):
        plan_session(cfg, "P01", 1, resume=True, log=lambda m: None)


def _chosen(run, trials):
    out = []
    for t in trials:
        t = run.choose(t)
        out.append(t)
        run.observe(t, _answer(t))
    return out
