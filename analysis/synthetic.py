"""Simulated observers with known psychometric functions, writing real session files.

This is what parameter-recovery tests, the benchmarks and ``make pilot`` (without
rendered stimuli) analyse: a small stimuli manifest (:func:`make_manifest`, the
columns of :mod:`stimuli.manifest`; images are not rendered, their paths and
hashes are placeholders) and, per observer and session, a session file written
by :mod:`experiment.session_file` (:func:`simulate`; the display and protocol
columns are the experiment config's defaults, as the runner records them), and
beside them, like ``experiment simulate``, the predictions file of
:mod:`experiment.predictions_file` with each condition's true ε̂25.  Every answer is a Bernoulli draw from the observer's
ψ(ε) = γ + (1 − γ − λ)(1 − exp(−(ε/α)^β)) (equations 3–4) for the trial's
condition; catch trials (identical pairs, ε = 0) answer "yes" with
probability γ.  Response times are log-normal; an answer slower than the
timeout is recorded as a timed-out "no", as the runner does.

The world of :func:`pilot_world`: the 25 % threshold of a condition is
s_illumination · sd σ3 · f_object (s = 0.5, 0.7, 0.8 for point, grace,
grassplain; f = 1, 1.15, 1.4 for sphere, tablecloth, bunny), so an analysis of
its data should find σ3 the best predictor and s near those values.

Observers differ (``spread``): α scaled by exp(N(0, spread)), γ and λ
jittered; with ``spread=0`` all share the condition's ψ, whose thresholds are
then the truth that :func:`true_thresholds` returns for recovery tests.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from experiment import predictions_file, session_file
from experiment.config import DisplaySection, ExperimentSection, TimingSection
from stimuli.files import atomic_write_text, file_sha256
from stimuli.manifest import read_manifest, write_manifest
from experiment.observers.weibull import Weibull
from experiment.psychometric import psi, threshold

#: The paper's scenes (Section 6): the sphere under three illuminations, two more objects under grassplain.
PAPER_SCENES = (("sphere", "point"), ("sphere", "grace"), ("sphere", "grassplain"),
                ("tablecloth", "grassplain"), ("bunny", "grassplain"))
PAPER_EPS = (3.0, 6.0, 9.0, 12.0, 15.0, 18.0)
#: sd σ1, σ2, σ3 (L*) of the synthetic materials at seed 2008, 64×64 texels (README, "Synthetic materials");
#: only a fallback for ``make pilot`` when ``out/statistics.csv`` has not been made.
NOMINAL_SD = {
    "alu": (30.1, 30.0, 8.5), "corduroy": (18.1, 16.8, 13.0), "fabric_dark": (13.0, 12.9, 7.1),
    "leather_dark": (15.1, 15.0, 3.8), "leather_light": (16.9, 16.8, 4.6), "impalla": (25.8, 25.1, 18.8),
    "wood_dark": (13.4, 12.9, 3.8), "wool": (15.3, 15.0, 8.4), "fabric_light": (16.1, 15.4, 8.9),
    "leather_real": (13.1, 12.1, 7.8), "proposte": (15.8, 13.1, 12.8), "pulli": (16.9, 15.6, 12.4),
    "wallpaper": (13.6, 11.6, 7.5), "wood_light": (20.9, 20.6, 4.0),
}
PILOT_S = {"point": 0.5, "grace": 0.7, "grassplain": 0.8}
PILOT_OBJECT = {"sphere": 1.0, "tablecloth": 1.15, "bunny": 1.4}


def sigmas_from_sd(sd: Mapping[str, Sequence[float]]) -> dict:
    """sd σ1–σ3 (L*) → the manifest's variances (L*²)."""
    return {m: tuple(float(v) ** 2 for v in s) for m, s in sd.items()}


def read_statistics(path) -> dict:
    """σ1–σ3 variances per material from ``stimuli make``'s ``statistics.csv``."""
    with open(path, newline="") as f:
        return {r["material"]: (float(r["sigma1"]), float(r["sigma2"]), float(r["sigma3"])) for r in csv.DictReader(f)}


def _k_of_eps(eps, sd3, n_images):
    """A made-up but monotone k(ε) (fewer images kept at larger ε, more for rough samples)."""
    return int(round(n_images / (1.0 + eps / (0.15 * sd3 + 0.5)) ** 1.3)) if eps > 0 else n_images


def make_manifest(path, sigmas: Mapping[str, Sequence[float]], scenes=PAPER_SCENES, eps=PAPER_EPS,
                  catch: bool = True, compression: Sequence[tuple] = (), n_images: int = 6561) -> list[dict]:
    """Write a manifest of reduction pairs (and identical catch pairs, compression pairs).

    Parameters
    ----------
    sigmas : mapping material → (σ1, σ2, σ3) variances, L*².
    scenes : (object, illumination) pairs.
    eps : tested ε of the reduction pairs.
    catch : add one identical pair (ε = 0) per material and scene.
    compression : (material, object, illumination) of LPCA-vs-LPCA+ pairs (pair_kind "compression").
    """
    rows = []

    def row(sid, kind, mat, obj, ill, e, k):
        s1, s2, s3 = sigmas[mat]
        return dict(stimulus_id=sid, pair_kind=kind, material=mat, object=obj, illumination=ill, eps=float(e),
                    reference_png=f"{obj}-{ill}-{mat}-ref.png", test_png=f"{sid}.png", width=800, height=800,
                    k=k, n_images=n_images, sigma1=s1, sigma2=s2, sigma3=s3, exposure=1.0,
                    btf_hash=f"synthetic-{mat}", index_hash=None if e == 0 else f"synthetic-{mat}-{e:g}",
                    scene_hash=f"synthetic-{obj}-{ill}", reference_sha256="0" * 64, test_sha256="0" * 64)

    for mat in sigmas:
        sd3 = math.sqrt(sigmas[mat][2])
        for obj, ill in scenes:
            if catch:
                rows.append(row(f"{obj}-{ill}-{mat}-catch", "identical", mat, obj, ill, 0.0, n_images))
            for e in eps:
                rows.append(row(f"{obj}-{ill}-{mat}-eps{e:g}", "reduction", mat, obj, ill, e,
                                _k_of_eps(e, sd3, n_images)))
    for mat, obj, ill in compression:
        rows.append(row(f"{obj}-{ill}-{mat}-lpca", "compression", mat, obj, ill, 0.0, n_images))
    write_manifest(path, rows)
    return rows


def pilot_world(sigmas: Mapping[str, Sequence[float]], beta=2.5, gamma=0.05, lam=0.03) -> Callable:
    """ψ per condition: 25 % threshold s_illumination · sd σ3 · f_object (module docstring)."""
    def truth(material, obj, illumination):
        e25 = PILOT_S.get(illumination, 0.7) * math.sqrt(sigmas[material][2]) * PILOT_OBJECT.get(obj, 1.0)
        return Weibull.with_threshold(e25, beta, gamma, lam)
    return truth


def constant_world(psi_params: Weibull) -> Callable:
    """The same ψ for every condition (recovery tests)."""
    return lambda material, obj, illumination: psi_params


def simulate(manifest_path, out_dir, truth: Callable, n_observers: int = 11, seed: int = 0, sessions: int = 2,
             spread: float = 0.0, compression_yes: Callable | None = None, exp_name: str = ExperimentSection.name,
             timeout_s: float | None = None, rt_median: float = 2.5, rt_sigma: float = 0.6,
             first_participant: int = 1) -> list[Path]:
    """Write one session file per observer and session, answers drawn from ``truth``.

    Parameters
    ----------
    manifest_path : the manifest (from :func:`make_manifest` or ``stimuli make``).
    out_dir : folder of the session files, named as the runner names real ones
        (PsychoPy's ``{participant}_{expName}_{date}.csv``, :func:`experiment.session_file.result_filename`).
    exp_name : the experiment name (default: the experiment config's default, as real sessions).
    truth : (material, object, illumination) → :class:`Weibull`, the population ψ.
    n_observers, seed, sessions : each observer sees every stimulus once, in a random order split into
        ``sessions`` files.
    spread : observer variability (log-sd of α; γ and λ jitter proportionally); 0 = identical observers.
    compression_yes : (material, object, illumination) → P("yes") for compression pairs (default 0.15).
    timeout_s : the response timeout (default: the experiment config's, ``[timing] timeout_s``); the
        display and the pause are the config's defaults too (:class:`experiment.config.DisplaySection`).

    Returns the paths written.
    """
    mrows = read_manifest(manifest_path)
    digest = file_sha256(manifest_path)
    display = DisplaySection()
    timing = TimingSection() if timeout_s is None else TimingSection(timeout_s=timeout_s)
    timeout_s = timing.timeout_s
    # what the runner records of its configured display and software (window = screen)
    setup = dict(session_file.setup_fields(display, timing), window_width_px=display.width_px,
                 window_height_px=display.height_px, measured_refresh_hz=None)
    rng = np.random.default_rng(seed)
    out_dir = Path(out_dir)
    paths = []
    for o in range(n_observers):
        pid = f"S{first_participant + o:03d}"
        a_mult = math.exp(rng.normal(0.0, spread)) if spread else 1.0
        g_jit = rng.normal(0.0, spread) if spread else 0.0
        l_jit = rng.normal(0.0, spread) if spread else 0.0
        order = rng.permutation(len(mrows))
        chunks = np.array_split(order, sessions)
        for s, chunk in enumerate(chunks, start=1):
            date = f"2008-09-{1 + (o % 28):02d}_{10 + s:02d}h00.00.000"
            sched = int(rng.integers(0, 2**31 - 1))
            lines = []
            clock = 5.0
            for t, idx in enumerate(chunk, start=1):
                m = mrows[idx]
                if m["pair_kind"] == "compression":
                    p_yes = compression_yes(m["material"], m["object"], m["illumination"]) if compression_yes else 0.15
                    trial_type = "main"
                else:
                    w = truth(m["material"], m["object"], m["illumination"])
                    g = float(np.clip(w.gamma * math.exp(g_jit), 0.0, 0.4))
                    lam = float(np.clip(w.lam * math.exp(l_jit), 0.0, 0.4))
                    p_yes = float(psi(m["eps"], w.alpha * a_mult, w.beta, g, lam))
                    trial_type = "catch" if m["pair_kind"] == "identical" else "main"
                yes = rng.random() < p_yes
                rt = float(rng.lognormal(math.log(rt_median), rt_sigma))
                timed_out = rt > timeout_s
                pause = None if t == 1 else timing.pause_s + float(rng.uniform(0.0, 0.016))
                clock += 0.0 if pause is None else pause
                row = dict(expName=exp_name, participant=pid, session=s, trial=t, trial_type=trial_type,
                           stimulus_id=m["stimulus_id"], pair_kind=m["pair_kind"], material=m["material"],
                           object=m["object"], illumination=m["illumination"], eps=m["eps"],
                           full_side="left" if rng.random() < 0.5 else "right",
                           response="no" if timed_out else ("yes" if yes else "no"),
                           rt=None if timed_out else round(rt, 4), timed_out=int(timed_out), onset=round(clock, 4),
                           pause_s=None if pause is None else round(pause, 4), schedule_seed=sched,
                           manifest=str(manifest_path), manifest_sha256=digest, date=date, **setup,
                           observer="simulated:weibull", age=None, sex=None, vision=None)
                clock += timeout_s if timed_out else rt
                lines.append(row)
            p = out_dir / session_file.result_filename(pid, exp_name, date)
            paths.append(session_file.write_rows(p, lines))
    _write_predictions(out_dir, truth, mrows)
    return paths


def _write_predictions(out_dir, truth, mrows):
    """The predictions file as ``experiment simulate`` writes it: the population ψ's ε̂25."""
    conds = sorted({(m["material"], m["object"], m["illumination"]) for m in mrows if m["pair_kind"] == "reduction"})
    pred = {}
    for c in conds:
        w = truth(*c)
        t = threshold(0.25, w.alpha, w.beta, w.gamma, w.lam)
        pred[c] = (t.value, t.status)
    return predictions_file.write(out_dir, pred, "synthetic:weibull")


def true_thresholds(truth: Callable, conditions, p: float = 0.25) -> dict:
    """ε at ψ = p of the population ψ of each (material, object, illumination)."""
    out = {}
    for c in conditions:
        w = truth(*c)
        out[c] = threshold(p, w.alpha, w.beta, w.gamma, w.lam).value
    return out


def write_truth(path, truth: Callable, conditions, sigmas=None, world: str = "") -> Path:
    """A JSON file of the true parameters and 25 % thresholds per condition (for the pilot report)."""
    data = {"world": world, "conditions": []}
    for c in conditions:
        w = truth(*c)
        data["conditions"].append({"material": c[0], "object": c[1], "illumination": c[2], "alpha": w.alpha,
                                   "beta": w.beta, "gamma": w.gamma, "lambda": w.lam,
                                   "eps25": threshold(0.25, w.alpha, w.beta, w.gamma, w.lam).value})
    if sigmas is not None:
        data["sigmas"] = {m: list(v) for m, v in sigmas.items()}
    return atomic_write_text(path, json.dumps(data, indent=1))


__all__ = ["Weibull", "PAPER_SCENES", "PAPER_EPS", "NOMINAL_SD", "PILOT_S", "PILOT_OBJECT", "sigmas_from_sd",
           "read_statistics", "make_manifest", "pilot_world", "constant_world", "simulate", "true_thresholds",
           "write_truth"]
