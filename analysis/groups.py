"""Which trials make a psychometric function: conditions and the pooled fits of the paper.

* ``condition``: one material × object × illumination (Table 3, one cell);
* ``scene``: one object × illumination pooled over all materials (Figure 7,
  "averaged psychometric functions for all tested BTF samples");
* ``material``: one material on the scaling object pooled over its
  illuminations (Table 3's AVG column, Figure 8's black curves);
* ``observer-scene`` / ``observer-condition``: the same for one participant.

Trials of reduction pairs (``pair_kind`` "reduction") and the identical catch
pairs ("identical", ε = 0) of the same conditions enter; practice trials and
compression pairs (see :mod:`analysis.compression`) do not.  Counts come from
:func:`analysis.fit.tally` (missing answers dropped and counted).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.data import Trials
from analysis.fit import tally

ALL = "*"
LEVELS = ("condition", "scene", "material", "observer-scene", "observer-condition")


@dataclass(frozen=True)
class Group:
    """The counts of one psychometric function and what they pool."""

    level: str
    material: str
    object: str
    illumination: str
    participant: str
    x: np.ndarray
    k: np.ndarray
    n: np.ndarray
    n_missing: int = 0
    #: Each observer's counts at ``x`` (rows: observers in sorted order; ``obs_k.sum(0) == k``), for the
    #: bootstrap's between-observer correlation (:func:`analysis.bootstrap.bootstrap`); None where not known.
    obs_k: np.ndarray | None = None
    obs_n: np.ndarray | None = None

    @property
    def key(self) -> str:
        return "|".join((self.level, self.material, self.object, self.illumination, self.participant))

    @property
    def label(self) -> str:
        parts = [p for p in (self.material, self.object, self.illumination) if p != ALL]
        if self.participant != ALL:
            parts.insert(0, self.participant)
        return " / ".join(parts) + ("" if self.level == "condition" else f" ({self.level})")


def psychometric_trials(trials: Trials) -> Trials:
    """The trials that enter psychometric functions: reduction pairs, and the catch (identical) pairs of
    conditions that have reduction pairs; no practice trials."""
    m = (trials.pair_kind == "reduction") & (trials.trial_type != "practice")
    conds = set(zip(trials.material[m], trials.object[m], trials.illumination[m]))
    ident = (trials.pair_kind == "identical") & (trials.trial_type != "practice")
    ident &= np.array([c in conds for c in zip(trials.material, trials.object, trials.illumination)], bool)
    return trials.select(m | ident)


def observer_tallies(participant, eps, yes, x):
    """``(obs_k, obs_n)``: the yes and trial counts of each participant (rows, sorted) at the levels ``x``
    (columns), missing answers dropped as :func:`analysis.fit.tally` drops them."""
    participant = np.asarray(participant)
    people = sorted(set(participant.tolist()))
    obs_k = np.zeros((len(people), len(x)), np.int64)
    obs_n = np.zeros((len(people), len(x)), np.int64)
    for i, who in enumerate(people):
        m = participant == who
        xi, ki, ni, _ = tally(eps[m], yes[m])
        j = np.searchsorted(x, xi)
        obs_k[i, j], obs_n[i, j] = ki, ni
    return obs_k, obs_n


def _groups_by(trials: Trials, keys, level, fixed=None):
    cols = [getattr(trials, k) for k in keys]
    out = []
    if not len(trials):
        return out
    combos = sorted(set(zip(*cols)))
    for combo in combos:
        m = np.ones(len(trials), bool)
        for c, v in zip(cols, combo):
            m &= c == v
        x, k, n, miss = tally(trials.eps[m], trials.yes[m])
        d = {"material": ALL, "object": ALL, "illumination": ALL, "participant": ALL}
        d.update(dict(zip(keys, combo)))
        if fixed:
            d.update(fixed)
        obs_k, obs_n = observer_tallies(trials.participant[m], trials.eps[m], trials.yes[m], x)
        out.append(Group(level, d["material"], d["object"], d["illumination"], d["participant"], x, k, n, miss,
                         obs_k, obs_n))
    return out


def build_groups(trials: Trials, scaling_object: str = "sphere", observer_fits: str = "scene") -> list[Group]:
    """Every group to fit, in a stable order: conditions, scenes, materials, observers."""
    t = psychometric_trials(trials)
    groups = _groups_by(t, ("material", "object", "illumination"), "condition")
    groups += _groups_by(t, ("object", "illumination"), "scene")
    so = t.select(t.object == scaling_object)
    if len(set(so.illumination)) > 1:
        groups += _groups_by(so, ("material",), "material", {"object": scaling_object})
    if observer_fits in ("scene", "both"):
        groups += _groups_by(t, ("participant", "object", "illumination"), "observer-scene")
    if observer_fits in ("condition", "both"):
        groups += _groups_by(t, ("participant", "material", "object", "illumination"), "observer-condition")
    return groups


__all__ = ["ALL", "LEVELS", "Group", "observer_tallies", "psychometric_trials", "build_groups"]
