"""The trial schedule of Section 6: every stimulus once, in a random order, split into sessions.

The paper showed its 240 stimuli "in a random order", "split into two
sessions", side by side with the full-data rendering on one side.  Here:

* The order is seeded by the participant id and the configuration
  (:func:`schedule_seed`), so a participant's sessions are reproducible and
  recorded (``schedule_seed`` in every row): session 2 is computed from the
  same permutation as session 1 and therefore never repeats one of its stimuli.
* One permutation of all main stimuli is cut into ``sessions`` consecutive,
  near-equal parts: the sessions are disjoint and together complete.
* The side of the full-data image is balanced inside every session and inside
  every ε level of it (counts differ by at most one), so that side cannot be
  confounded with degradation; which side starts is random.
* Optional catch trials (identical pairs: the reference image twice, ``eps = 0``)
  are spread over the sessions and mixed into the order; manifest rows of
  ``pair_kind = identical`` are catch trials too.  Optional practice trials
  (drawn from the stimuli) open every session.  Both are marked in
  ``trial_type`` so that the analysis can tell them apart.

The adaptive design (:func:`build_adaptive_schedule`) fixes the same things in
advance (which condition each trial belongs to, its type, its side, the order and
the sessions) and leaves each main trial's ε open: QUEST+
(:mod:`experiment.adaptive`) chooses it from the answers so far when the trial
comes (:func:`with_stimulus`).

Pure: numpy and the manifest rows in, a list of :class:`Trial` out.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace

import numpy as np

#: Part of every seed: a change to the algorithm below changes every order, and the
#: runner then refuses to mix sessions drawn by different versions (see run.py).
SCHEDULE_VERSION = 1


@dataclass(frozen=True)
class Trial:
    session: int
    #: 1-based position within the session (practice trials first).
    trial: int
    trial_type: str            # main | catch | practice
    stimulus_id: str
    full_side: str             # left | right: where the reference (full-data) image is
    left_png: str              # image paths relative to the manifest
    right_png: str
    eps: float                 # 0 for catch trials; NaN for an adaptive trial not yet chosen
    row: dict = field(compare=False, repr=False)
    #: An adaptive main trial: the condition is fixed (``row`` holds its material, object and
    #: illumination), the stimulus and ε are chosen when it comes (:func:`with_stimulus`).
    adaptive: bool = False

    @property
    def open(self) -> bool:
        """An adaptive trial whose stimulus is not chosen yet."""
        return self.adaptive and not self.stimulus_id

    @property
    def key(self) -> tuple:
        """What must match between a session file row and the schedule on --resume."""
        return (self.trial, self.trial_type, self.stimulus_id, self.full_side)


def stimulus_key(rows) -> str:
    """Hash of the set of stimuli (ids and conditions, not image bytes).

    Re-rendering the same stimuli (new PNG bytes) keeps every order, so a
    re-render between session 1 and 2 does not make the sessions overlap; the
    manifest's own SHA-256 is recorded per row for provenance.
    """
    items = sorted(f"{r['stimulus_id']}|{r['pair_kind']}|{r['material']}|{r['object']}|"
                   f"{r['illumination']}|{r['eps']!r}" for r in rows)
    return hashlib.sha256("\n".join(items).encode()).hexdigest()


def schedule_seed(participant: str, config_key: str, stimuli_key: str) -> int:
    """63-bit seed from the participant id, the schedule settings and the stimulus set."""
    blob = f"v{SCHEDULE_VERSION}\n{participant}\n{config_key}\n{stimuli_key}".encode()
    return int.from_bytes(hashlib.sha256(blob).digest()[:8], "big") >> 1


def _sides(n: int, rng) -> list[str]:
    """n sides alternating from a random start: as balanced as n allows."""
    first = int(rng.integers(2))
    return ["left" if (k + first) % 2 == 0 else "right" for k in range(n)]


def _assign_sides(items: list[dict], rng) -> None:
    """Balance the full-data side within the list and within each ε level of it."""
    by_eps: dict[float, list[dict]] = {}
    for it in items:
        by_eps.setdefault(it["eps"], []).append(it)
    ordered = []
    for eps in sorted(by_eps):
        group = by_eps[eps]
        ordered.extend(group[k] for k in rng.permutation(len(group)))
    # Alternating along the strata-ordered list balances every stratum (±1) and the whole (±1).
    for it, side in zip(ordered, _sides(len(ordered), rng)):
        it["full_side"] = side


def condition_of(row) -> tuple[str, str, str]:
    """(material, object, illumination): the condition of a manifest or session row."""
    return row["material"], row["object"], row["illumination"]


def _pair(row: dict, full_side: str, identical: bool) -> tuple[str, str]:
    """(left, right) image paths of a trial: the reference on ``full_side`` (twice for a catch trial)."""
    ref, test = row["reference_png"], (row["reference_png"] if identical else row["test_png"])
    return (ref, test) if full_side == "left" else (test, ref)


def with_stimulus(t: Trial, row: dict) -> Trial:
    """The open adaptive trial ``t`` showing the manifest row ``row`` (of its condition)."""
    if condition_of(row) != condition_of(t.row):
        raise ValueError(f"{row['stimulus_id']} is not of the condition of trial {t.trial}")
    left, right = _pair(row, t.full_side, identical=False)
    return replace(t, stimulus_id=row["stimulus_id"], eps=float(row["eps"]), left_png=left, right_png=right,
                   row=row)


def _catch_rows(rows, per_condition: int) -> list[dict]:
    """Catch trials: for each condition, the reference image shown twice."""
    first: dict[tuple, dict] = {}
    for r in rows:
        if r["pair_kind"] == "identical":
            continue
        first.setdefault((r["material"], r["object"], r["illumination"]), r)
    return [r for r in first.values() for _ in range(per_condition)]


def build_schedule(rows, participant: str, sessions: int, seed: int,
                   catch_per_condition: int = 0, practice_trials: int = 0) -> list[Trial]:
    """All trials of all sessions of one participant, in presentation order.

    ``rows`` are manifest rows (:func:`stimuli.manifest.read_manifest`).  The
    result is deterministic for (``rows`` as a set, ``sessions``, ``seed``, the
    two counts); the manifest's row order does not matter.
    """
    if sessions < 1:
        raise ValueError("sessions must be >= 1")
    rows = sorted(rows, key=lambda r: r["stimulus_id"])       # independent of file order
    main = [r for r in rows if r["pair_kind"] != "identical"]
    catch = [r for r in rows if r["pair_kind"] == "identical"] + _catch_rows(rows, catch_per_condition)
    if len(main) + len(catch) < sessions:
        raise ValueError(f"{len(main) + len(catch)} stimuli cannot fill {sessions} sessions")
    rng = np.random.default_rng(seed)
    main_parts = np.array_split(rng.permutation(len(main)), sessions)
    # Catch trials are split in the opposite direction so that the remainders of the
    # two splits do not pile up in the first session.
    catch_parts = np.array_split(rng.permutation(len(catch)), sessions)[::-1]

    trials: list[Trial] = []
    for s in range(sessions):
        items = [dict(row=main[k], trial_type="main", eps=main[k]["eps"]) for k in main_parts[s]]
        items += [dict(row=catch[k], trial_type="catch", eps=0.0) for k in catch_parts[s]]
        _assign_sides([it for it in items if it["trial_type"] == "main"], rng)
        catches = [it for it in items if it["trial_type"] == "catch"]
        for it, side in zip(catches, _sides(len(catches), rng)):
            it["full_side"] = side
        items = [items[k] for k in rng.permutation(len(items))]
        if practice_trials:
            pick = rng.choice(len(main), size=min(practice_trials, len(main)), replace=False)
            practice = [dict(row=main[k], trial_type="practice", eps=main[k]["eps"]) for k in pick]
            for it, side in zip(practice, _sides(len(practice), rng)):
                it["full_side"] = side
            items = practice + items
        for t, it in enumerate(items, start=1):
            r = it["row"]
            left, right = _pair(r, it["full_side"], identical=it["trial_type"] == "catch")
            trials.append(Trial(session=s + 1, trial=t, trial_type=it["trial_type"],
                                stimulus_id=r["stimulus_id"], full_side=it["full_side"],
                                left_png=left, right_png=right, eps=float(it["eps"]), row=r))
    return trials


def build_adaptive_schedule(rows, participant: str, sessions: int, seed: int, trials_per_observer: int,
                            catch_per_condition: int = 0, practice_trials: int = 0) -> list[Trial]:
    """The adaptive design's trials of all sessions of one participant, in presentation order.

    ``trials_per_observer`` main trials are shared out over the conditions (material ×
    object × illumination of the non-identical manifest rows): ``T // C`` each, one more
    for ``T % C`` conditions drawn by the seed.  Catch trials, practice trials, the
    split into sessions, the random order and the balanced sides are those of
    :func:`build_schedule`; a main trial is open (:attr:`Trial.open`): its condition and
    side are fixed, its stimulus is chosen when it comes (:func:`with_stimulus`).
    Deterministic for (``rows`` as a set, the counts, ``seed``).
    """
    if sessions < 1:
        raise ValueError("sessions must be >= 1")
    rows = sorted(rows, key=lambda r: r["stimulus_id"])
    main_rows = [r for r in rows if r["pair_kind"] != "identical"]
    conds = sorted({condition_of(r) for r in main_rows})
    if not conds:
        raise ValueError("the manifest has no stimulus pair for the adaptive design to choose from")
    catch = [r for r in rows if r["pair_kind"] == "identical"] + _catch_rows(rows, catch_per_condition)
    rng = np.random.default_rng(seed)
    base, extra = divmod(trials_per_observer, len(conds))
    more = set(rng.permutation(len(conds))[:extra].tolist())
    main = [dict(zip(("material", "object", "illumination"), c)) for ci, c in enumerate(conds)
            for _ in range(base + (ci in more))]
    if len(main) + len(catch) < sessions:
        raise ValueError(f"{len(main) + len(catch)} trials cannot fill {sessions} sessions")
    main_parts = np.array_split(rng.permutation(len(main)), sessions)
    catch_parts = np.array_split(rng.permutation(len(catch)), sessions)[::-1]
    trials: list[Trial] = []
    for s in range(sessions):
        items = [dict(row=main[k], trial_type="main") for k in main_parts[s]]
        catches = [dict(row=catch[k], trial_type="catch") for k in catch_parts[s]]
        for group in (items, catches):           # ε is not known yet: balanced over the session
            for it, side in zip([group[k] for k in rng.permutation(len(group))], _sides(len(group), rng)):
                it["full_side"] = side
        items = items + catches
        items = [items[k] for k in rng.permutation(len(items))]
        if practice_trials:
            pick = rng.choice(len(main_rows), size=min(practice_trials, len(main_rows)), replace=False)
            practice = [dict(row=main_rows[k], trial_type="practice") for k in pick]
            for it, side in zip(practice, _sides(len(practice), rng)):
                it["full_side"] = side
            items = practice + items
        for t, it in enumerate(items, start=1):
            r, kind = it["row"], it["trial_type"]
            if kind == "main":
                trials.append(Trial(session=s + 1, trial=t, trial_type=kind, stimulus_id="", full_side=it["full_side"],
                                    left_png="", right_png="", eps=float("nan"), row=r, adaptive=True))
                continue
            left, right = _pair(r, it["full_side"], identical=kind == "catch")
            trials.append(Trial(session=s + 1, trial=t, trial_type=kind, stimulus_id=r["stimulus_id"],
                                full_side=it["full_side"], left_png=left, right_png=right,
                                eps=0.0 if kind == "catch" else float(r["eps"]), row=r))
    return trials


def schedule_for(rows, participant: str, seed: int, experiment) -> list[Trial]:
    """The schedule of ``[experiment]`` (:class:`experiment.config.ExperimentSection`): the
    constant design's (:func:`build_schedule`) or the adaptive one's (:func:`build_adaptive_schedule`)."""
    e = experiment
    if e.design == "adaptive":
        return build_adaptive_schedule(rows, participant, e.sessions, seed, e.trials_per_observer,
                                       e.catch_per_condition, e.practice_trials)
    return build_schedule(rows, participant, e.sessions, seed, e.catch_per_condition, e.practice_trials)


def session_trials(trials, session: int) -> list[Trial]:
    return [t for t in trials if t.session == session]
