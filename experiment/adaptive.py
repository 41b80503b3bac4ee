"""QUEST+ (Watson 2017) over an ε grid: where the adaptive design puts each trial.

The adaptive design (``[experiment] design = "adaptive"``) keeps, for every
participant, one posterior per condition (material × object × illumination)
over the parameters of the same ψ the analysis fits, equations 3–4,

    ψ(ε; α, β, γ, λ) = γ + (1 − γ − λ)(1 − exp(−(ε/α)^β)),

on a grid (:class:`ParamGrid`, from ``[adaptive]`` of the experiment config).
Each answer multiplies the posterior of its condition by ψ ("yes") or 1 − ψ
("no") at the ε shown (a catch trial, the identical pair, at ε = 0); the next
trial of a condition shows the ε of the manifest that minimises, after one more
answer, the expected value of the ``[adaptive] target``:

* ``"threshold"`` (the default): the posterior variance of log ε̂25, the 25 %
  threshold of equation 5 that the analysis reports, as a function of the grid
  point (QUEST+ with a marginal target, Watson 2017: the parameters that do not
  set ε̂25 are not worth trials of their own);
* ``"entropy"``: the entropy of the whole posterior over (α, β, γ, λ), QUEST+'s
  default rule (questplus's ``min_entropy``).

The prior (``[adaptive] prior``) is uniform over the grid (``"uniform"``), or
(``"pooled"``, the default) the likelihood of the answers that earlier observers
gave in the same condition, raised to ``prior_weight``, times the uniform one:
with 3 trials per condition and observer (120 trials) an observer's own answers
barely move a uniform posterior, so that every observer would be shown nearly
the same few ε, while the pooled fit of the analysis sees all observers' answers
at once (README "Adaptive design").  The posteriors only choose where to look:
the thresholds are then fitted by the analysis from all observers' trials,
exactly as for the constant design.

Two implementations of the same update and choice, which a test holds equal:

* :class:`QuestPlusPosterior` — the reference, PyPI's ``questplus``
  (what PsychoPy's ``QuestPlusHandler`` wraps), whose likelihood table is
  replaced by :func:`likelihood_yes` (this project's ψ; ``questplus``'s own
  linear-scale Weibull is the same function, to rounding) and whose posterior
  starts at the prior; questplus updates it and chooses by entropy, the
  threshold target is :func:`expected_threshold_variance` of its posterior; the
  runner and ``experiment simulate`` use it, one update and choice taking about
  3 ms (9 ms with the entropy target; default grid, 14 levels) in the 2 s pause
  between two trials;
* :class:`BatchPosterior` — many posteriors at once in NumPy (the benchmark's
  millions of simulated updates), either target by a few matrix products.

Pure: numpy (and questplus) only; no PsychoPy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from experiment.config import ADAPTIVE_PRIORS, ADAPTIVE_TARGETS
from experiment.psychometric import P_THRESHOLD, psi, thresholds_array
from experiment.schedule import Trial, condition_of, with_stimulus

#: The answers of the yes/no task, in the order of QUEST+'s outcome domain.
OUTCOMES = ("yes", "no")


@dataclass(frozen=True)
class ParamGrid:
    """The parameter grid of the posteriors: α (geometric), β, γ, λ of equations 3–4.

    The ``"uniform"`` prior is uniform over the grid (so uniform in log α); the ``"pooled"`` one
    (:func:`log_prior_from_counts`) multiplies it by the earlier observers' likelihood.
    """
    alpha: tuple[float, ...]
    beta: tuple[float, ...]
    gamma: tuple[float, ...]
    lam: tuple[float, ...]

    @classmethod
    def geometric(cls, alpha_min: float, alpha_max: float, alpha_n: int, beta, gamma, lam) -> "ParamGrid":
        alpha = np.geomspace(alpha_min, alpha_max, alpha_n)
        return cls(tuple(float(a) for a in alpha), tuple(map(float, beta)), tuple(map(float, gamma)),
                   tuple(map(float, lam)))

    @classmethod
    def from_config(cls, section) -> "ParamGrid":
        """The grid of ``[adaptive]`` (:class:`experiment.config.AdaptiveSection`)."""
        s = section
        return cls.geometric(s.alpha_min, s.alpha_max, s.alpha_n, s.beta, s.gamma, s.lam)

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return len(self.alpha), len(self.beta), len(self.gamma), len(self.lam)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def mesh(self) -> tuple[np.ndarray, ...]:
        """α, β, γ, λ broadcast to :attr:`shape` (``ij`` order: α outermost)."""
        return tuple(np.meshgrid(self.alpha, self.beta, self.gamma, self.lam, indexing="ij"))


def likelihood_yes(levels, grid: ParamGrid) -> np.ndarray:
    """ψ(ε; α, β, γ, λ) (equation 3 with the Weibull of equation 4) for every level and grid point.

    Returns
    -------
    ndarray, shape (len(levels),) + grid.shape
    """
    a, b, g, lam = grid.mesh()
    x = np.asarray(levels, float).reshape((-1, 1, 1, 1, 1))
    return psi(x, a, b, g, lam)


#: What the choice of the next ε minimises (``[adaptive] target``), and where a posterior starts
#: (``[adaptive] prior``): the config's choices, defined once there.
TARGETS, PRIORS = ADAPTIVE_TARGETS, ADAPTIVE_PRIORS


def log_threshold(grid: ParamGrid) -> np.ndarray:
    """log ε̂25 (equation 5, ψ = :data:`~experiment.psychometric.P_THRESHOLD`) at every grid point, flat
    (``ij`` order), the quantity whose posterior variance the ``"threshold"`` target minimises."""
    if max(grid.gamma) >= P_THRESHOLD or max(grid.lam) >= 1 - P_THRESHOLD:
        raise ValueError(f"the threshold target needs every gamma < {P_THRESHOLD} and lam < {1 - P_THRESHOLD} "
                         f"(else psi never crosses {P_THRESHOLD} above eps = 0), got gamma {list(grid.gamma)}, "
                         f"lam {list(grid.lam)}")
    a, b, g, lam = grid.mesh()
    t, _ = thresholds_array(P_THRESHOLD, a, b, g, lam)
    return np.log(t).ravel()


def log_prior_from_counts(counts, levels, grid: ParamGrid, weight: float = 1.0) -> np.ndarray:
    """The ``"pooled"`` prior, as a log density over the grid (flat, ``ij`` order, up to a constant):
    ``weight`` × the binomial log likelihood of ``counts``, ``{ε: (yes, n)}`` of earlier observers in
    one condition (ε = 0: catch trials); ε that are no level of ``levels`` (nor 0) are refused."""
    levels = np.asarray(levels, float)
    out = np.zeros(grid.size)
    if not counts:
        return out
    x = np.array(sorted(counts), float)
    bad = [e for e in x if e != 0 and e not in levels]
    if bad:
        raise ValueError(f"prior counts at eps {bad}: no level of this condition ({levels.tolist()})")
    yes = likelihood_yes(x, grid).reshape(len(x), -1)
    k = np.array([counts[e][0] for e in x], float)[:, None]
    n = np.array([counts[e][1] for e in x], float)[:, None]
    out = (k * np.log(yes) + (n - k) * np.log1p(-yes)).sum(axis=0)
    return weight * out


def expected_threshold_variance(P: np.ndarray, L_yes: np.ndarray, t: np.ndarray) -> np.ndarray:
    """E over the next answer of the posterior variance of ``t`` (log ε̂25 per grid point), per level.

    ``P``: posteriors, shape (n, G); ``L_yes``: ψ per level and grid point, (levels, G).  With
    p_o = Σ P L_o, m_o = Σ P L_o t, s_o = Σ P L_o t², the posterior after answer o has variance
    s_o/p_o − (m_o/p_o)², so the expectation is Σ_o (s_o − m_o²/p_o).  Returns (n, levels)."""
    out = np.zeros((P.shape[0], L_yes.shape[0]))
    for Lo in (L_yes, 1.0 - L_yes):
        p = P @ Lo.T
        m = (P * t) @ Lo.T
        s2 = (P * (t * t)) @ Lo.T
        out += s2 - m * m / np.maximum(p, np.finfo(float).tiny)
    return out


def _check_choice(target, grid):
    if target not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}, not {target!r}")
    return log_threshold(grid) if target == "threshold" else None


def _normalised(log_prior, size) -> np.ndarray:
    lp = np.zeros(size) if log_prior is None else np.asarray(log_prior, float).reshape(-1, size)
    lp = np.atleast_2d(lp)
    p = np.exp(lp - lp.max(axis=1, keepdims=True))
    return p / p.sum(axis=1, keepdims=True)


def _check_levels(levels) -> np.ndarray:
    levels = np.asarray(levels, float)
    if levels.ndim != 1 or len(levels) == 0 or np.any(levels <= 0) or len(np.unique(levels)) != len(levels):
        raise ValueError(f"QUEST+ levels must be distinct positive eps values, got {levels.tolist()}")
    return levels


class QuestPlusPosterior:
    """One condition's posterior for one observer, kept by PyPI ``questplus`` (the reference).

    Parameters
    ----------
    levels : sequence of float
        The ε the condition can show (its manifest rows), all > 0.
    grid : ParamGrid
        The parameter grid.
    target : str
        What the next ε minimises (:data:`TARGETS`): the expected posterior variance of
        log ε̂25 (``"threshold"``) or questplus's own expected entropy (``"entropy"``).
    log_prior : array of grid.size, optional
        The prior's log density (flat, ``ij`` order; :func:`log_prior_from_counts`);
        None: uniform.
    """

    def __init__(self, levels, grid: ParamGrid, target: str = "threshold", log_prior=None):
        import questplus                          # xarray behind it: loaded only where a posterior is made
        import xarray as xr
        self.levels = _check_levels(levels)
        self.grid = grid
        self.qp = questplus.QuestPlus(
            stim_domain={"intensity": self.levels},
            param_domain={"threshold": np.array(grid.alpha), "slope": np.array(grid.beta),
                          "lower_asymptote": np.array(grid.gamma), "lapse_rate": np.array(grid.lam)},
            outcome_domain={"response": np.array(OUTCOMES)}, func="weibull", stim_scale="linear",
            stim_selection_method="min_entropy", param_estimation_method="mean")
        # This project's ψ in place of questplus's own (the same function; a test compares them).
        lik = self.qp.likelihoods
        if lik.dims[0] != "response":              # pragma: no cover - another questplus layout
            raise RuntimeError(f"questplus likelihoods in an unexpected layout {lik.dims}")
        yes = likelihood_yes(self.levels, grid)
        dims = ("intensity", "threshold", "slope", "lower_asymptote", "lapse_rate")
        table = np.stack([yes, 1.0 - yes]).transpose([0] + [1 + dims.index(d) for d in lik.dims[1:]])
        self.questplus_likelihoods = lik.copy()
        self.qp.likelihoods = xr.DataArray(table, dims=lik.dims, coords=lik.coords)
        self._catch = None
        self.target, self._t = target, _check_choice(target, grid)
        self._yes = yes.reshape(len(self.levels), -1)
        if log_prior is not None:                  # questplus's posterior starts at the prior
            pdims = ("threshold", "slope", "lower_asymptote", "lapse_rate")
            prior = xr.DataArray(_normalised(log_prior, grid.size).reshape(grid.shape), dims=pdims)
            self.qp.prior = prior.transpose(*self.qp.prior.dims).assign_coords(self.qp.prior.coords)
            self.qp.posterior = self.qp.prior.copy()

    def update(self, eps: float, response: str) -> None:
        """The answer ``response`` ("yes"/"no") to ε = ``eps`` (a level, or 0 for a catch trial)."""
        if eps == 0:
            # ε = 0 is no level QUEST+ chooses (catch trials are placed by the schedule), so
            # its likelihood is applied to questplus's posterior here, as questplus's update does.
            if self._catch is None:
                import xarray as xr
                p = likelihood_yes([0.0], self.grid)[0]
                post = self.qp.posterior
                self._catch = {o: xr.DataArray(v, dims=("threshold", "slope", "lower_asymptote", "lapse_rate"))
                               .transpose(*post.dims) for o, v in zip(OUTCOMES, (p, 1.0 - p))}
            post = self.qp.posterior * self._catch[response].values
            self.qp.posterior = post / post.sum()
            return
        self.qp.update(stim={"intensity": float(eps)}, outcome={"response": response})

    def next_eps(self) -> float:
        """The level that minimises the target's expected value after one more answer (the first of equal ones)."""
        if self.target == "entropy":
            return float(self.qp.next_stim["intensity"])
        return float(self.levels[int(np.argmin(self.expected_threshold_variance()))])

    def expected_threshold_variance(self) -> np.ndarray:
        """:func:`expected_threshold_variance` of questplus's posterior, per level."""
        return expected_threshold_variance(self.posterior().reshape(1, -1), self._yes, self._t)[0]

    def posterior(self) -> np.ndarray:
        """The posterior as an array of :attr:`ParamGrid.shape` (α, β, γ, λ)."""
        return self.qp.posterior.transpose("threshold", "slope", "lower_asymptote", "lapse_rate").values

    def expected_entropy(self) -> np.ndarray:
        """Expected entropy after one more answer, per level (questplus's own computation)."""
        new = self.qp.posterior * self.qp.likelihoods
        pk = new.sum(dim=list(self.qp.param_domain))
        new = new / pk
        with np.errstate(divide="ignore", invalid="ignore"):
            h = -(new * np.log(new)).sum(dim=list(self.qp.param_domain))
        return (pk * h).sum(dim="response").transpose("intensity").values


def _xlogx(v):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(v > 0, v * np.log(np.where(v > 0, v, 1.0)), 0.0)


class BatchPosterior:
    """``n`` posteriors over one condition's levels at once, in NumPy (the same rule as questplus).

    The expected entropy of level s after one more answer, with P the posterior
    and L_o(s) the likelihood of outcome o, is

        E[H](s) = Σ_o [ p_o log p_o − Σ_θ P L_o (log P + log L_o) ],   p_o = Σ_θ P L_o,

    which is questplus's −Σ_o p_o Σ_θ P' log P' with P' = P L_o / p_o written out, so
    that it takes four matrix products for all posteriors and levels.

    The threshold target is :func:`expected_threshold_variance`, three matrix products an outcome.

    Parameters
    ----------
    n : int
        Number of posteriors (e.g. simulated observers × experiments).
    levels, grid, target :
        As :class:`QuestPlusPosterior`.
    log_prior : array (grid.size,) or (n, grid.size), optional
        The priors' log densities (one for all, or one a posterior); None: uniform.
    """

    def __init__(self, n: int, levels, grid: ParamGrid, target: str = "threshold", log_prior=None):
        self.levels = _check_levels(levels)
        self.grid = grid
        yes = likelihood_yes(np.concatenate([[0.0], self.levels]), grid).reshape(len(self.levels) + 1, -1)
        self.L = np.stack([yes, 1.0 - yes])                       # (outcome, 1 + level, θ); level 0 is ε = 0
        self.LlogL = _xlogx(self.L[:, 1:])
        self.target, self._t = target, _check_choice(target, grid)
        self.P = np.array(np.broadcast_to(_normalised(log_prior, grid.size), (n, grid.size)))

    def reset(self, which, log_prior=None) -> None:
        """Posteriors ``which`` start again, at ``log_prior`` ((grid.size,) or one row each; None: uniform)."""
        which = np.asarray(which)
        self.P[which] = np.broadcast_to(_normalised(log_prior, self.grid.size), (len(which), self.grid.size))

    def update(self, which, eps, yes) -> None:
        """Answers ``yes`` (bool array) of posteriors ``which`` (index array) to ε ``eps``
        (levels, or 0 for a catch trial)."""
        which = np.asarray(which)
        x = np.concatenate([[0.0], self.levels])
        eps = np.broadcast_to(np.asarray(eps, float), which.shape)
        col = np.minimum(np.searchsorted(x, eps), len(x) - 1)
        if np.any(x[col] != eps):
            raise ValueError(f"eps {sorted(set(eps[x[col] != eps].tolist()))} is no level of this posterior "
                             f"(0 or one of {self.levels.tolist()})")
        o = np.where(np.asarray(yes, bool), 0, 1)
        post = self.P[which] * self.L[o, col]
        self.P[which] = post / post.sum(axis=1, keepdims=True)

    def expected_entropy(self, which=None) -> np.ndarray:
        """E[H] per posterior and level, shape (len(which), len(levels))."""
        P = self.P if which is None else self.P[np.asarray(which)]
        logP = np.log(np.where(P > 0, P, 1.0))
        PlogP = P * logP
        out = np.zeros((len(P), len(self.levels)))
        for o in range(2):
            Lo = self.L[o, 1:]
            pk = P @ Lo.T
            out += _xlogx(pk) - PlogP @ Lo.T - P @ self.LlogL[o].T
        return out

    def expected_threshold_variance(self, which=None) -> np.ndarray:
        """E[Var log ε̂25] per posterior and level, shape (len(which), len(levels))."""
        P = self.P if which is None else self.P[np.asarray(which)]
        t = self._t if self._t is not None else log_threshold(self.grid)
        return expected_threshold_variance(P, self.L[0, 1:], t)

    def next_eps(self, which=None) -> np.ndarray:
        """The level of least expected target (:attr:`target`) for each posterior (the first of equal ones)."""
        crit = self.expected_entropy(which) if self.target == "entropy" else self.expected_threshold_variance(which)
        return self.levels[np.argmin(crit, axis=1)]


class AdaptiveRun:
    """One participant's posteriors, one per condition, and the choice of each open trial's stimulus.

    Parameters
    ----------
    rows : manifest rows
        The stimuli; a condition's levels are the ε of its non-identical rows.
    grid : ParamGrid
        The parameter grid of every posterior.
    posterior : class
        :class:`QuestPlusPosterior` (the runner's) or anything with its ``update``
        and ``next_eps`` and the same constructor.
    target : str
        :data:`TARGETS`, as :class:`QuestPlusPosterior`.
    prior_counts : dict, optional
        ``{condition: {ε: (yes, n)}}``, the earlier observers' answers (the ``"pooled"``
        prior, :func:`log_prior_from_counts`); a condition left out starts uniform.
    prior_weight : float
        The power of their likelihood.
    """

    def __init__(self, rows, grid: ParamGrid, posterior=QuestPlusPosterior, target: str = "threshold",
                 prior_counts=None, prior_weight: float = 1.0):
        self.by_condition: dict[tuple, dict[float, dict]] = {}
        for r in sorted(rows, key=lambda r: r["stimulus_id"]):
            if r["pair_kind"] != "identical":
                self.by_condition.setdefault(condition_of(r), {}).setdefault(float(r["eps"]), r)
        self.grid, self._make = grid, posterior
        self.target, self.prior_counts, self.prior_weight = target, dict(prior_counts or {}), prior_weight
        _check_choice(target, grid)
        self.posteriors: dict[tuple, object] = {}
        self._next: dict[tuple, float] = {}         # a condition's choice, kept until its next answer

    def posterior_of(self, cond):
        if cond not in self.posteriors:
            levels = sorted(self.by_condition[cond])
            counts = self.prior_counts.get(cond)
            lp = log_prior_from_counts(counts, levels, self.grid, self.prior_weight) if counts else None
            self.posteriors[cond] = self._make(levels, self.grid, target=self.target, log_prior=lp)
        return self.posteriors[cond]

    def prepare(self, trials) -> None:
        """Make the posteriors of the open ``trials``' conditions now (questplus and xarray load,
        tens of ms a posterior), so that no pause of the session waits for them."""
        for t in trials:
            if t.open:
                self.posterior_of(condition_of(t.row))

    def choose(self, t: Trial) -> Trial:
        """``t`` with its stimulus: for an open trial the manifest row of its condition at the ε
        QUEST+ chooses now; any other trial as it is."""
        if not t.open:
            return t
        cond = condition_of(t.row)
        if cond not in self._next:
            self._next[cond] = self.posterior_of(cond).next_eps()
        return with_stimulus(t, self.by_condition[cond][self._next[cond]])

    def observe(self, t: Trial, response: str) -> None:
        """The answer to trial ``t`` (chosen): its condition's posterior is updated; practice
        trials and conditions without pairs (an identical manifest row of its own) change nothing."""
        cond = condition_of(t.row)
        if t.trial_type == "practice" or cond not in self.by_condition:
            return
        self.posterior_of(cond).update(0.0 if t.trial_type == "catch" else t.eps, response)
        self._next.pop(cond, None)

    def replay(self, trials, rows) -> list[str]:
        """Rebuild the posteriors from answered ``rows`` (session-file rows, in the order they were
        answered) of the schedule ``trials``; returns what does not match (empty: the state is
        exactly that of the run that wrote them).  Each open trial must show the stimulus that
        QUEST+ chooses from the answers before it, every other trial its scheduled stimulus."""
        by_key = {(t.session, t.trial): t for t in trials}
        problems = []
        for r in rows:
            t = by_key.get((r["session"], r["trial"]))
            if t is None or (t.trial_type, t.full_side) != (r["trial_type"], r["full_side"]):
                problems.append(f"session {r['session']} trial {r['trial']}: not the trial the schedule has there")
                break
            t = self.choose(t)
            if t.stimulus_id != r["stimulus_id"]:
                problems.append(f"session {r['session']} trial {r['trial']}: {r['stimulus_id']} (eps {r['eps']:g}) was "
                                f"shown, but QUEST+ chooses {t.stimulus_id} (eps {t.eps:g}) from the answers before it")
                break
            self.observe(t, r["response"])
        return problems


__all__ = ["OUTCOMES", "TARGETS", "PRIORS", "ParamGrid", "likelihood_yes", "log_threshold", "log_prior_from_counts",
           "expected_threshold_variance", "QuestPlusPosterior", "BatchPosterior", "AdaptiveRun"]
