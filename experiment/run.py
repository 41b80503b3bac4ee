"""One session of Section 6's experiment, for a real observer or for simulated ones.

A session (``run_session``):

1. validates the participant id (it becomes a file name) and the session number;
2. reads the manifest and computes the participant's schedule
   (:mod:`experiment.schedule`), refusing to go on if the participant's earlier
   session files were drawn from a different schedule (their sessions would
   overlap);
3. finds what is already answered, reading each of the participant's files with
   the reader the analysis uses (:func:`experiment.session_file.check_files`):
   a file that ``analyze`` would refuse is refused here too, before anything is
   appended to it; without ``--resume`` an existing session is an error (a
   session is never run twice by accident); with ``--resume`` a torn last line
   is repaired and exactly the unanswered trials remain; a file that holds no
   trial (a run stopped before its first answer) is ignored;
4. checks every image still to be shown: it exists, decodes, has the manifest's
   size and fits the display; anything wrong is listed and nothing starts;
5. takes the session's lock (:func:`experiment.session_file.session_lock`): a
   second run of the same session is refused, naming the lock file; under the
   lock it reads the files again (and repairs), and refuses a resume whose rows
   would not match the session's (:data:`~experiment.session_file.SESSION_COLUMNS`:
   another config, manifest or software version since the session started);
6. opens the window, warns where it differs from the configured display,
   shows the instructions, and runs the trials: each answered trial is one
   fsynced row before the next trial starts; Escape aborts the trial on screen
   and asks whether to stop; going on shows that trial again after the pause.

The run stops cleanly, its rows kept and the resume command logged, when the
operator stops it (Escape, then Q; exit status 0), when a stimulus image cannot
be read any more (status 2), on Ctrl-C (130) and on SIGTERM (143).

``simulate_sessions`` runs the same schedules without a window for simulated
observers (:mod:`experiment.simulate`) and writes files of the same format.
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import shlex
import signal
import sys
from dataclasses import dataclass
from datetime import datetime, timedelta
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _pkg_version
from pathlib import Path

import numpy as np
from PIL import Image

from stimuli.errors import UserError
from stimuli.files import atomic_write_text, file_sha256
from stimuli.manifest import ManifestError, image_path, read_manifest

from experiment import predictions_file, session_file
from experiment.adaptive import AdaptiveRun, ParamGrid
from experiment.config import SAFE_NAME, ExperimentConfig
from experiment.schedule import (Trial, build_schedule, condition_of, schedule_for, schedule_seed, session_trials,
                                 stimulus_key, with_stimulus)
from experiment.observers.weibull import WeibullModel
from experiment.session_file import SessionFile
from experiment.simulate import load_model


class SessionError(UserError):
    """A session that cannot start or continue; the message says why and what to do."""


def check_participant(pid: str) -> str:
    """Refuse ids that could leave the results folder or clash with the file-name pattern."""
    if not isinstance(pid, str) or not SAFE_NAME.fullmatch(pid):
        raise SessionError(f"participant id {pid!r} refused: use 1-64 letters, digits, '-' or '_', "
                           f"starting with a letter or digit (it becomes part of a file name)")
    return pid


@dataclass
class Plan:
    """Everything a session needs before the window opens."""
    cfg: ExperimentConfig
    participant: str
    session: int
    manifest: Path
    manifest_sha256: str
    seed: int
    trials: list[Trial]          # all trials of this session
    todo: list[Trial]            # not yet answered
    file: Path | None            # existing session file to append to (resume), else None
    previous: list[dict]         # rows already answered in this session
    #: The adaptive design's posteriors, replayed from every answer so far (None: constant design).
    adaptive: AdaptiveRun | None = None


def load_stimuli(cfg: ExperimentConfig):
    path = cfg.manifest_path
    rows = read_manifest(path)                   # ManifestError names file, row, column
    if not rows:
        raise ManifestError(f"{path}: no stimuli (the manifest has a header only)")
    return path, rows


def participant_seed(cfg: ExperimentConfig, participant: str, rows) -> int:
    return schedule_seed(participant, cfg.schedule_key(), stimulus_key(rows))


def plan_session(cfg: ExperimentConfig, participant: str, session: int, resume: bool,
                 log=print, dry_run: bool = False) -> Plan:
    """What session ``session`` of ``participant`` still has to show (see the module doc).

    With ``resume`` a torn last line is moved aside (:func:`~experiment.session_file.repair_torn_tail`);
    ``dry_run`` changes nothing on disk and leaves a torn last line out as the repair would.
    """
    check_participant(participant)
    n = cfg.experiment.sessions
    if not (isinstance(session, int) and 1 <= session <= n):
        raise SessionError(f"session {session!r} does not exist: {cfg.source} has "
                           f"experiment.sessions = {n}")
    manifest, rows = load_stimuli(cfg)
    seed = participant_seed(cfg, participant, rows)
    e = cfg.experiment
    schedule = schedule_for(rows, participant, seed, e)
    trials = session_trials(schedule, session)

    mine, previous, others = [], [], {}
    for path in session_file.session_files(cfg.results_path, participant, e.name):
        got = _read_session_file(path, repair=resume and not dry_run, keep_torn=resume and dry_run, log=log)
        if got.empty or got.rows[0]["participant"] != participant:
            continue
        first = got.rows[0]                          # one session per file: every row alike
        if first["schedule_seed"] != seed:
            raise SessionError(
                f"{path} was drawn from another schedule (schedule_seed {first['schedule_seed']}, now {seed}): "
                f"the stimuli, experiment.sessions, seed_salt, catch, practice or design settings "
                f"([experiment] design, trials_per_observer, [adaptive]) changed "
                f"since {participant}'s earlier session, and the sessions would overlap. Restore "
                f"them, or use another experiment.name for a new experiment")
        if first["session"] != session:
            others.setdefault(first["session"], []).extend(got.rows)
            continue
        bad = session_file.manifest_problems(got.rows, got.lines, rows, manifest)
        if bad:
            raise SessionError("\n".join(f"{path}: {p}" for p in bad[:10]) + f"\n{_refused(path)}")
        mine.append(path)
        previous += got.rows
    if len(mine) > 1:
        raise SessionError(f"{participant} session {session} has answers in {len(mine)} files ("
                           + ", ".join(str(m) for m in mine) + "); analyze refuses a session held twice. "
                           "Keep the one file that holds the session and move the other(s) out of "
                           f"{cfg.results_path}")

    by_trial = {t.trial: t for t in trials}
    for r in previous:
        t = by_trial.get(r["trial"])
        # an adaptive trial's stimulus is checked by the replay below
        got_key = (r["trial"], r["trial_type"], t.stimulus_id if t is not None and t.open else r["stimulus_id"],
                   r["full_side"])
        if t is None or t.key != got_key:
            raise SessionError(f"trial {r['trial']} of session {session} in {mine[-1]} is not the "
                               f"trial the schedule has there; the file does not belong to this "
                               f"configuration")
    done = {r["trial"] for r in previous}
    if mine and not resume:
        raise SessionError(f"{participant} session {session} already has {len(done)} of {len(trials)} "
                           f"trials answered in {mine[-1]}; use --resume to continue it "
                           f"(a session is never run twice into new files)")
    todo = [t for t in trials if t.trial not in done]
    adaptive = None
    if e.design == "adaptive":
        previous.sort(key=lambda r: r["trial"])
        adaptive = replay_adaptive(cfg, participant, session, rows, schedule, others, previous,
                                   mine[-1] if mine else None, dry_run=dry_run, log=log)
    return Plan(cfg, participant, session, manifest, file_sha256(manifest), seed, trials, todo,
                mine[-1] if mine else None, previous, adaptive)


def replay_adaptive(cfg: ExperimentConfig, participant: str, session: int, rows, schedule, others: dict,
                    previous: list, path, dry_run: bool = False, log=print) -> AdaptiveRun:
    """The posteriors of ``participant`` before the next trial of ``session``: the prior
    (``[adaptive] prior``; the pooled one from :func:`pooled_prior`), then every answer of the
    earlier sessions (which must be complete: the posteriors carry over), then this session's,
    replayed in the order they were given (:meth:`experiment.adaptive.AdaptiveRun.replay`)."""
    later = sorted(k for k in others if k > session)
    if later:
        raise SessionError(f"{participant} already has answers in session {later[0]}: the adaptive design's "
                           f"sessions run in order (each continues the posteriors of the one before), so "
                           f"session {session} cannot start after it")
    earlier = []
    for k in range(1, session):
        want = len(session_trials(schedule, k))
        got = sorted(others.get(k, []), key=lambda r: r["trial"])
        if len(got) != want:
            raise SessionError(f"{participant} session {k} has {len(got)} of its {want} trials answered: in the "
                               f"adaptive design session {session} continues the posteriors of session {k}, "
                               f"so finish session {k} first (experiment run ... --session {k} --resume)")
        earlier += got
    counts = None
    if cfg.adaptive.prior == "pooled":
        counts = pooled_prior(cfg, participant, rows, fresh=not (earlier or previous or any(others.values())),
                              write=not dry_run, log=log)
    run = make_adaptive_run(cfg, rows, counts)
    problems = run.replay(schedule, earlier + previous)
    if problems:
        raise SessionError(f"{participant}: replaying the answers so far does not give the trials the files "
                           f"hold ({problems[0]}){' in ' + str(path) if path else ''}; the files were not "
                           f"written with this configuration ([experiment] and [adaptive] of {cfg.source})")
    return run


def make_adaptive_run(cfg: ExperimentConfig, rows, prior_counts=None) -> AdaptiveRun:
    """A participant's :class:`~experiment.adaptive.AdaptiveRun` as ``[adaptive]`` says, starting at
    ``prior_counts`` (``{condition: {ε: (yes, n)}}``) where the prior is pooled."""
    a = cfg.adaptive
    return AdaptiveRun(rows, ParamGrid.from_config(a), target=a.target,
                       prior_counts=prior_counts if a.prior == "pooled" else None, prior_weight=a.prior_weight)


def prior_filename(participant: str, exp_name: str) -> str:
    """The pooled prior of ``participant``'s adaptive sessions, beside the session files."""
    return f"{participant}_{exp_name}_prior.json"


def count_answers(session_rows, manifest_rows, counts=None) -> dict:
    """``{condition: {ε: [yes, n]}}`` of the main and catch trials (ε = 0) of ``session_rows`` whose
    stimulus is a row of ``manifest_rows`` (a main trial's with the same ε): others are no data about
    these stimuli."""
    known = {r["stimulus_id"]: float(r["eps"]) for r in manifest_rows}
    counts = {} if counts is None else counts
    for r in session_rows:
        if r["stimulus_id"] not in known or r["trial_type"] not in ("main", "catch") or (
                r["trial_type"] == "main" and known[r["stimulus_id"]] != float(r["eps"])):
            continue
        eps = 0.0 if r["trial_type"] == "catch" else float(r["eps"])
        c = counts.setdefault(condition_of(r), {}).setdefault(eps, [0, 0])
        c[0] += r["response"] == "yes"
        c[1] += 1
    return counts


def _prior_json(participant: str, exp_name: str, sources: list, counts: dict) -> str:
    return json.dumps({"participant": participant, "experiment": exp_name,
                       "what": "the answers of other participants that this participant's adaptive posteriors "
                               "start from (experiment.run.pooled_prior)",
                       "sources": sources,
                       "counts": [[*cond, eps, k, n] for cond in sorted(counts)
                                  for eps, (k, n) in sorted(counts[cond].items())]}, indent=1) + "\n"


def read_prior_file(path) -> dict:
    """The counts ``{condition: {ε: (yes, n)}}`` of a :func:`prior_filename` file."""
    try:
        got = json.loads(Path(path).read_text())
        counts = {}
        for m, o, i, eps, k, n in got["counts"]:
            counts.setdefault((m, o, i), {})[float(eps)] = (int(k), int(n))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SessionError(f"{path}: not a prior file ({exc})") from exc
    return counts


def pooled_prior(cfg: ExperimentConfig, participant: str, rows, fresh: bool, write: bool = True,
                 log=print) -> dict:
    """The pooled prior's counts of ``participant``: ``{condition: {ε: (yes, n)}}``.

    Where the participant has no answer yet (``fresh``) they are the answers that every
    *other* participant's session files of this experiment in the results folder hold
    now (main and catch trials of this manifest's stimuli; a torn last line left out,
    a file with other problems skipped and logged); they are written to
    :func:`prior_filename` (replacing one that no answer depends on yet, unless not
    ``write``).  Once the participant has answers, the posteriors must start where they
    started, so that file is read back, never recomputed: a resume or the next session
    replays the same prior whatever other participants added meanwhile."""
    e = cfg.experiment
    path = cfg.results_path / prior_filename(participant, e.name)
    if not fresh:
        if not path.is_file():
            raise SessionError(f"{participant} has adaptive answers but no {path.name} in {cfg.results_path}: the "
                               f"pooled prior their posteriors started from is lost, so they cannot be replayed. "
                               f"Restore the file, or set [adaptive] prior = \"uniform\" only if the sessions "
                               f"were run with it")
        return read_prior_file(path)
    pat = re.compile(r"(.+)_" + re.escape(e.name) + r"_" + session_file._FILE_DATE_RE + r"\.csv")
    files = []
    if cfg.results_path.is_dir():
        for p in sorted(cfg.results_path.iterdir()):
            m = pat.fullmatch(p.name)
            if m and m.group(1) != participant:
                files.append(p)
    counts, sources = {}, []
    for got in session_file.check_files(files):
        bad = [p for p in got.problems if p is not got.torn]
        if bad:
            log(f"adaptive prior: {got.path.name} left out ({bad[0]})")
            continue
        if not got.rows or got.rows[0]["participant"] == participant:
            continue
        before = sum(n for c in counts.values() for _, n in c.values())
        count_answers(got.rows, rows, counts)
        sources.append([got.path.name, sum(n for c in counts.values() for _, n in c.values()) - before])
    counts = {c: {eps: tuple(v) for eps, v in d.items()} for c, d in counts.items()}
    if write:
        atomic_write_text(path, _prior_json(participant, e.name, sources, counts))
        n = sum(n for c in counts.values() for _, n in c.values())
        log(f"adaptive prior of {participant}: {n} answers of {len(sources)} other session file(s) "
            f"({path.name})")
    return counts


def _refused(path) -> str:
    """Why the runner refuses a file with problems other than a torn last line, and what to do."""
    return (f"analyze refuses this file too, so the runner does not continue it: correct the line(s) named "
            f"({Path(path).with_suffix('.log').name} beside it records what the runs did), or move the file "
            f"out of the results folder")


def _read_session_file(path, repair: bool, keep_torn: bool, log) -> session_file.SessionRead:
    """A participant's session file read as the analysis reads it; a torn last line is
    repaired (``repair``) or left out (``keep_torn``: the file as the repair would leave it);
    any other problem is a :class:`SessionError`."""
    got = session_file.check_files([path])[0]
    if got.torn is not None and repair:
        session_file.repair_torn_tail(path, log=log)
        got = session_file.check_files([path])[0]
    problems = [p for p in got.problems if not (keep_torn and p is got.torn)]
    if problems:
        only_torn = problems == [got.torn]
        raise SessionError(got.message() + ("" if only_torn else f"\n{_refused(path)}"))
    return got


def image_problems(manifest: Path, trials, display) -> list[str]:
    """What is wrong with the images of ``trials``: each exists, decodes, has the
    manifest's size and SHA-256, and a pair fits the display at native size."""
    d = display
    problems, seen = [], set()
    for t in trials:
        r = t.row
        for col in ("reference_png", "test_png"):
            rel = r[col]
            if (rel, r["width"], r["height"]) in seen:
                continue
            seen.add((rel, r["width"], r["height"]))
            p = image_path(manifest, rel)
            what = f"{r['stimulus_id']} {col} {rel}"
            if not p.is_file():
                problems.append(f"{what}: missing ({p})")
                continue
            try:
                with Image.open(p) as im:
                    im.load()
                    size = im.size
            except Exception as e:                # any decoder error is a broken file
                problems.append(f"{what}: cannot be decoded ({type(e).__name__}: {e})")
                continue
            if size != (r["width"], r["height"]):
                problems.append(f"{what}: {size[0]}x{size[1]} px, the manifest says "
                                f"{r['width']}x{r['height']}")
                continue
            want = r["reference_sha256" if col == "reference_png" else "test_sha256"]
            if file_sha256(p) != want:
                # Another file than the one the manifest (and so the analysis) describes.
                problems.append(f"{what}: its SHA-256 differs from the manifest's "
                                f"({'reference' if col == 'reference_png' else 'test'}_sha256); "
                                f"re-run `make stimuli` so that manifest and images match")
        reach = d.seam_strip_reach_px
        if r.get("object_margin_px") is not None and reach > r["object_margin_px"]:
            problems.append(f"{r['stimulus_id']}: the seam strip (display.seam_strip_px = {d.seam_strip_px}) "
                            f"reaches {reach} px into each image, but the object comes within "
                            f"{r['object_margin_px']} px of the images' edges")
        if 2 * r["width"] + d.gap_px > d.width_px or r["height"] > d.height_px:
            problems.append(f"{r['stimulus_id']}: a pair of {r['width']}x{r['height']} px images does not "
                            f"fit the {d.width_px}x{d.height_px} display at native size")
    return problems


def _listed(problems: list[str]) -> str:
    shown = problems[:50] + ([f"... and {len(problems) - 50} more"] if len(problems) > 50 else [])
    return "\n  " + "\n  ".join(shown)


def check_images(plan: Plan, trials=None) -> None:
    """Every image the session still shows is usable (:func:`image_problems`); else a
    :class:`SessionError` that lists them all."""
    trials = plan.todo if trials is None else trials
    if plan.adaptive is not None:                # any stimulus of an open trial's condition may come
        conds = {condition_of(t.row): t for t in trials if t.open}
        trials = [t for t in trials if not t.open] + [with_stimulus(t, r) for c, t in conds.items()
                                                      for r in plan.adaptive.by_condition[c].values()]
    problems = image_problems(plan.manifest, trials, plan.cfg.display)
    if problems:
        raise SessionError(f"{plan.participant} session {plan.session} cannot start: "
                           f"{len(problems)} problem(s) with the stimuli of {plan.manifest}:" + _listed(problems))


def check_stimuli(cfg: ExperimentConfig) -> tuple[Path, list, list]:
    """Every image of every session of the study (``experiment check`` without a
    participant); returns (manifest, its rows, all trials), else a :class:`SessionError`."""
    manifest, rows = load_stimuli(cfg)
    e = cfg.experiment
    # Any participant's schedule shows every manifest row and its catch trials: the order does not matter here.
    # (the constant design's schedule: every stimulus the adaptive design may choose, too)
    trials = build_schedule(rows, "check", e.sessions, 0, e.catch_per_condition, e.practice_trials)
    problems = image_problems(manifest, trials, cfg.display)
    if problems:
        raise SessionError(f"{manifest}: {len(problems)} problem(s) with its stimuli; no session can start "
                           f"until they are fixed:" + _listed(problems))
    return manifest, rows, trials


def _constant_fields(cfg: ExperimentConfig, plan: Plan, date_iso: str, observer: str,
                     window_size=None, frame_rate=None, psychopy_version=None, demographics=None) -> dict:
    demo = demographics or {}
    return dict(expName=cfg.experiment.name, participant=plan.participant, session=plan.session,
                schedule_seed=plan.seed, manifest=str(plan.manifest), manifest_sha256=plan.manifest_sha256,
                date=date_iso,
                **session_file.setup_fields(cfg.display, cfg.timing, psychopy_version, cfg.experiment.design),
                window_width_px=window_size[0] if window_size else None,
                window_height_px=window_size[1] if window_size else None,
                measured_refresh_hz=frame_rate, observer=observer,
                age=demo.get("age"), sex=demo.get("sex") or None, vision=demo.get("vision") or None)


def _trial_fields(t: Trial) -> dict:
    r = t.row
    return dict(trial=t.trial, trial_type=t.trial_type, stimulus_id=t.stimulus_id,
                pair_kind="identical" if t.trial_type == "catch" else r["pair_kind"],
                material=r["material"], object=r["object"], illumination=r["illumination"],
                eps=t.eps, full_side=t.full_side)


def check_demographics(age, sex, vision) -> dict:
    out = {}
    if age not in (None, ""):
        try:
            out["age"] = int(age)
        except (TypeError, ValueError):
            raise SessionError(f"age {age!r}: expected a whole number of years") from None
        if not 0 < out["age"] < 130:
            raise SessionError(f"age {age!r}: expected a number of years between 1 and 129")
    if sex not in (None, ""):
        if sex not in ("female", "male", "other"):
            raise SessionError(f"sex {sex!r}: expected female, male or other (or leave it out)")
        out["sex"] = sex
    if vision not in (None, ""):
        if vision not in ("normal", "corrected"):
            raise SessionError(f"vision {vision!r}: expected normal or corrected (or leave it out)")
        out["vision"] = vision
    return out


class _Log:
    """Messages to stderr and to ``NAME.log`` beside the session file (appended, never rewritten)."""

    def __init__(self):
        self.path = None
        self._pending = []

    def __call__(self, msg: str) -> None:
        print(f"experiment: {msg}", file=sys.stderr, flush=True)
        line = f"{datetime.now().astimezone().isoformat(timespec='seconds')} {msg}\n"
        if self.path is None:
            self._pending.append(line)
        else:
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(line)

    def attach(self, csv_path: Path) -> None:
        self.path = csv_path.with_suffix(".log")
        for line in self._pending:
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(line)
        self._pending = []


class Terminated(BaseException):
    """SIGTERM during a session, raised in the main thread so that the run stops as on Ctrl-C.

    A BaseException like KeyboardInterrupt: no ``except Exception`` on the way swallows it."""


@contextlib.contextmanager
def _sigterm_raises():
    """SIGTERM raises :class:`Terminated` inside the block (the default would end the process
    without a word); the previous handler comes back after it."""
    def handler(signum, frame):
        raise Terminated()
    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:                           # not the main thread: signals stay as they are
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _psychopy_version() -> str | None:
    """The installed PsychoPy, known before the window (and PsychoPy) is opened."""
    try:
        return _pkg_version("psychopy")
    except PackageNotFoundError:
        return None


def resume_command(cfg: ExperimentConfig, plan: Plan) -> str:
    """The command line that continues ``plan``'s session."""
    return (f"experiment run --config {shlex.quote(str(cfg.source))} --participant {plan.participant} "
            f"--session {plan.session} --resume")


@dataclass
class _Progress:
    """How far a run got, and the one message that says so when it stops before the end."""
    cfg: ExperimentConfig
    plan: Plan
    log: object
    answered: int

    def stop(self, why: str) -> None:
        total = len(self.plan.trials)
        self.log(f"{why}: {self.answered} of {total} trials answered, {total - self.answered} left; "
                 f"continue with: {resume_command(self.cfg, self.plan)}")


def run_session(cfg: ExperimentConfig, participant: str, session: int, resume: bool = False,
                demographics: dict | None = None, screenshot_dir=None) -> int:
    """Run (or resume) one session with a real observer.  Returns a process exit code:
    0 when complete or stopped by the operator, 2 when a stimulus image could not be
    read mid-session, 130 after Ctrl-C, 143 after SIGTERM (rows kept in every case)."""
    log = _Log()
    # A first look that changes nothing, so that a refusal (a bad image, a bad file) writes nothing.
    plan = plan_session(cfg, participant, session, resume, log=log, dry_run=True)
    if not plan.todo:
        return _complete(plan)
    check_images(plan)
    with session_file.session_lock(cfg.results_path, participant, cfg.experiment.name, session, log=log):
        # Under the lock: the repair, and whatever another run added before it let go.
        plan = plan_session(cfg, participant, session, resume, log=log)
        if not plan.todo:
            return _complete(plan)
        return _run_locked(cfg, plan, log, demographics, screenshot_dir)


def _complete(plan: Plan) -> int:
    print(f"experiment: {plan.participant} session {plan.session} is already complete "
          f"({len(plan.trials)} trials in {plan.file}); nothing to do", file=sys.stderr)
    return 0


def _run_locked(cfg: ExperimentConfig, plan: Plan, log, demographics, screenshot_dir) -> int:
    participant, session = plan.participant, plan.session
    demo = dict(demographics or {})
    if plan.previous:                            # keep what the start dialog recorded the first time
        last = plan.previous[-1]
        for key in ("age", "sex", "vision"):
            if demo.get(key) in (None, "") and last.get(key) not in (None, ""):
                demo[key] = last[key]
    now = datetime.now().astimezone()
    date_iso = plan.previous[0]["date"] if plan.previous else now.isoformat(timespec="milliseconds")
    const = _constant_fields(cfg, plan, date_iso, "human", psychopy_version=_psychopy_version(),
                             demographics=demo)
    changed = session_file.continuation_problems(plan.previous, const)
    if changed:
        raise SessionError(f"{participant} session {session} cannot go on in {plan.file}: the rows of this run "
                           f"would differ from the session's in {'; '.join(changed)}. analyze reads a file as "
                           f"one session only when these agree: run with the configuration, stimuli and "
                           f"software the session started with")
    progress = _Progress(cfg, plan, log, len(plan.trials) - len(plan.todo))
    if plan.adaptive is not None:
        plan.adaptive.prepare(plan.todo)         # before the window: the first pause must not wait for it
    with _sigterm_raises():
        try:
            win = open_window(cfg, screenshot_dir)   # before any file: a failure leaves nothing behind
            try:
                if plan.file is not None:
                    out = SessionFile.open_append(plan.file)
                    log.attach(out.path)
                    log(f"resuming {participant} session {session} in {out.path.name}: "
                        f"{len(plan.todo)} of {len(plan.trials)} trials left")
                else:
                    out = SessionFile.create(cfg.results_path, participant, cfg.experiment.name, now)
                    log.attach(out.path)
                    log(f"{participant} session {session}: {len(plan.todo)} trials, writing {out.path}")
                with out:
                    for w in win.check():
                        log(f"display check: {w}")
                    # Onsets are seconds since the session's start (its `date`) on the wall clock, so
                    # they keep increasing across a resume; within a run they follow PsychoPy's clock.
                    session_start = datetime.fromisoformat(date_iso).timestamp()
                    to_session_clock = datetime.now().timestamp() - win.now() - session_start
                    const = dict(const, window_width_px=win.size[0], window_height_px=win.size[1],
                                 measured_refresh_hz=win.frame_rate)
                    return _trial_loop(cfg, plan, win, out, const, to_session_clock, log, progress)
            finally:
                win.close()
        except KeyboardInterrupt:
            progress.stop("interrupted (Ctrl-C)")
            return 130
        except Terminated:
            progress.stop("terminated (SIGTERM)")
            return 143


def open_window(cfg: ExperimentConfig, screenshot_dir=None):
    """The PsychoPy window, or a SessionError that says why there is none."""
    try:
        from experiment.window import SessionWindow        # PsychoPy is imported only from here on
        return SessionWindow(cfg, screenshot_dir=screenshot_dir)
    except Exception as e:                       # no display, no OpenGL, no keyboard backend
        raise SessionError(f"cannot open the experiment window ({type(e).__name__}: {e}); run on the "
                           f"lab display (DISPLAY={os.environ.get('DISPLAY', '')!r}); `make setup` installs "
                           f"the libraries PsychoPy needs on Debian") from None


class StimulusImageError(UserError):
    """A stimulus image that cannot be read during a session; the message names it and its trial."""


def read_pair(manifest: Path, t: Trial) -> tuple:
    """The left and right images of trial ``t``, decoded to RGB; :class:`StimulusImageError`
    when one cannot be read (deleted, broken, a disk gone since the check before the start)."""
    out = []
    for rel in (t.left_png, t.right_png):
        path = image_path(manifest, rel)
        try:
            with Image.open(path) as im:
                out.append(im.convert("RGB"))
        except Exception as e:                   # any OS or decoder error: the file is not usable
            raise StimulusImageError(f"stimulus image {path} of trial {t.trial} ({t.stimulus_id}) cannot be "
                                     f"read ({type(e).__name__}: {e}); restore it (`experiment check` "
                                     f"lists every image problem)") from None
    return tuple(out)


def _trial_loop(cfg, plan: Plan, win, out: SessionFile, const: dict, to_session_clock: float, log,
                progress: _Progress) -> int:
    k, tm = cfg.keys, cfg.timing
    todo = list(plan.todo)

    def stop() -> int:
        progress.stop("stopped by the operator")
        return 0

    while True:
        got = win.message(cfg.text.instructions, [k.start, k.quit])
        if got == k.start:
            break
        if win.confirm_quit():
            return stop()
    practice_left = sum(t.trial_type == "practice" for t in todo)
    t_blank = win.blank()
    i = 0
    while i < len(todo):
        # In the pause: the adaptive design's choice of the stimulus (QUEST+ over the answers so
        # far, the last one included); the pause's end below does not wait for it (t_blank is
        # the offset flip), so the choice takes nothing from the observer's time.
        t = todo[i] if plan.adaptive is None else plan.adaptive.choose(todo[i])
        try:
            left, right = read_pair(plan.manifest, t)
        except StimulusImageError as e:
            progress.stop(f"stopped: {e}")
            return 2
        win.load(left, right, shot_name=f"{plan.participant}_s{plan.session}_t{t.trial:03d}")
        win.prepare()
        if not win.wait_until(t_blank + tm.pause_s):
            if win.confirm_quit():
                return stop()
            t_blank = win.blank()                # the pause starts again
            continue
        res = win.present()
        if res.aborted:
            # Escape on a trial: nothing is recorded for it; it is shown again after the pause.
            log(f"trial {t.trial} ({t.stimulus_id}) aborted by the quit key")
            if win.confirm_quit():
                return stop()
            t_blank = win.blank()
            continue
        row = dict(const, **_trial_fields(t), response=res.response, rt=res.rt,
                   timed_out=int(res.timed_out), onset=res.onset + to_session_clock,
                   pause_s=res.onset - t_blank)
        out.append(row)                          # on disk before the next trial starts
        progress.answered += 1
        if plan.adaptive is not None:            # in the pause: the offset flip came before the row
            plan.adaptive.observe(t, row["response"])
        if row["pause_s"] > tm.pause_s + 0.1:
            log(f"trial {t.trial}: the pause before it was {row['pause_s']:.3f} s, "
                f"not {tm.pause_s:g} s (recorded in pause_s)")
        t_blank = res.offset
        i += 1
        if t.trial_type == "practice":
            practice_left -= 1
            if practice_left == 0 and i < len(todo):
                while win.message(cfg.text.practice_done, [k.start, k.quit]) != k.start:
                    if win.confirm_quit():
                        return stop()
                t_blank = win.blank()
    log(f"{plan.participant} session {plan.session} complete: {len(plan.trials)} trials in {out.path}")
    win.message(cfg.text.done, [], timeout=tm.end_s)
    return 0


# --- simulated observers ----------------------------------------------------------------

def simulate_sessions(cfg: ExperimentConfig, participants: int, model_name: str, seed: int,
                      out_dir: Path, prefix: str) -> list[Path]:
    """Every session of ``participants`` simulated observers, one file per session.

    Responses are Bernoulli(p_yes(row)); response times log-normal
    (``simulate.rt_median_s``, ``rt_sigma``); an rt beyond the timeout is a
    timeout, recorded as "no" like the real runner does.  Onsets advance by
    rt (or the timeout) plus the pause, as in a real session.

    In the adaptive design the observers run one after another, as a lab's would: with
    ``[adaptive] prior = "pooled"`` each starts from the answers of the simulated observers
    before it in this call (not from other files in ``out_dir``), kept beside its files as
    the runner keeps it (:func:`prior_filename`).
    """
    manifest, rows = load_stimuli(cfg)
    model = load_model(model_name, cfg, manifest, rows)
    label = getattr(model, "observer_label", f"simulated:{model_name}")
    rng = np.random.default_rng(seed)
    observers = model.draw_observers(participants, rng)
    sha = file_sha256(manifest)
    e, tm, sim = cfg.experiment, cfg.timing, cfg.simulate
    width = max(2, len(str(participants)))
    start = datetime.now().astimezone().replace(microsecond=0)
    written = []
    pooled = {}                                  # the answers of the observers before (the pooled prior)
    for k, obs in enumerate(observers, start=1):
        pid = check_participant(f"{prefix}{k:0{width}d}")
        pseed = participant_seed(cfg, pid, rows)
        schedule = schedule_for(rows, pid, pseed, e)
        adaptive = None
        if e.design == "adaptive":
            prior = {c: {eps: tuple(v) for eps, v in d.items()} for c, d in pooled.items()}
            adaptive = make_adaptive_run(cfg, rows, prior)
            if cfg.adaptive.prior == "pooled":       # as the runner keeps it: beside the session files
                Path(out_dir).mkdir(parents=True, exist_ok=True)
                atomic_write_text(Path(out_dir) / prior_filename(pid, e.name),
                                  _prior_json(pid, e.name, [[f.name, None] for f in written], prior))
        for s in range(1, e.sessions + 1):
            trials = session_trials(schedule, s)
            plan = Plan(cfg, pid, s, manifest, sha, pseed, trials, trials, None, [], adaptive)
            when = start + timedelta(days=s - 1)   # sessions on separate days, as a lab would
            const = _constant_fields(cfg, plan, when.isoformat(timespec="milliseconds"), label)
            clock = 0.0
            with SessionFile.create(out_dir, pid, e.name, when, durable=False) as f:
                for t in trials:
                    t = t if adaptive is None else adaptive.choose(t)
                    p = obs.p_yes(dict(t.row, pair_kind="identical") if t.trial_type == "catch" else t.row)
                    if not 0.0 <= p <= 1.0:
                        raise SessionError(f"model {model_name}: p_yes = {p} for {t.stimulus_id}")
                    rt = float(sim.rt_median_s * np.exp(sim.rt_sigma * rng.standard_normal()))
                    says_yes = bool(rng.random() < p)
                    timed_out = rt >= tm.timeout_s
                    clock += tm.pause_s
                    f.append(dict(const, **_trial_fields(t),
                                  response="yes" if says_yes and not timed_out else "no",
                                  rt=None if timed_out else rt, timed_out=int(timed_out),
                                  onset=clock, pause_s=tm.pause_s))
                    if adaptive is not None:
                        adaptive.observe(t, "yes" if says_yes and not timed_out else "no")
                    clock += tm.timeout_s if timed_out else rt
            written.append(f.path)
            if adaptive is not None:
                count_answers(session_file.read_rows(f.path), rows, pooled)
    _write_predictions(out_dir, model, model_name, rows)
    return written


def _write_predictions(out_dir: Path, model, model_name: str, rows) -> Path | None:
    """The predictions file beside simulated session files (:mod:`experiment.predictions_file`):
    the 25 % threshold each condition's model predicts, which ``analyze`` shows beside the fitted ones."""
    if not hasattr(model, "predicted_thresholds"):
        return None
    # the image model knows its rows (and their image differences) already
    pred = model.predicted_thresholds(rows) if isinstance(model, WeibullModel) else model.predicted_thresholds()
    return predictions_file.write(out_dir, pred, model_name)
