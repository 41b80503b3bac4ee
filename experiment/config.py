"""``config/experiment.toml``: the settings of the yes/no experiment of Section 6.

The paper (Section 6, "Experimental Procedure") fixes the protocol: all stimuli
in a random order, split into two sessions, the question "Can you spot any
differences in the material covering the two objects?", at most 10 s per
answer (then "no"), a 2 s pause between stimuli, on a 20.1" 1600×1200 60 Hz
gamma-2.2 display viewed from 0.9 m so that each object subtends about 9°.
Those are the defaults below; a lab changes them here, never in code.

Tables map to frozen dataclasses and are validated by
:func:`stimuli.configfile.load_toml` (unknown keys, types and ranges are
errors naming ``file: table.key``).  Pure Python: no PsychoPy.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from stimuli.configfile import ConfigError, check, load_toml, resolve_path

DEFAULT_EXPERIMENT_CONFIG = Path(__file__).resolve().parent.parent / "config" / "experiment.toml"

#: Participant ids and experiment names become file names (``results/{participant}_{expName}_{date}.csv``),
#: so they are limited to characters that cannot leave the results folder or confuse a shell.
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")

#: The designs of ``[experiment] design``.
DESIGNS = ("constant", "adaptive")
#: ``[adaptive] target`` and ``prior`` (experiment.adaptive's TARGETS and PRIORS).
ADAPTIVE_TARGETS = ("threshold", "entropy")
ADAPTIVE_PRIORS = ("pooled", "uniform")

QUESTION = "Can you spot any differences in the material covering the two objects?"

INSTRUCTIONS = (
    "On each screen you will see two images of an object side by side.\n\n"
    "Question: {question}\n\n"
    "Press {yes} for YES (you see a difference) or {no} for NO.\n"
    "Answer as soon as you have decided; after {timeout:g} seconds the next pair comes.\n\n"
    "Press {start} to begin."
)


@dataclass(frozen=True)
class ExperimentSection:
    #: expName of the result files (``results/{participant}_{name}_{date}.csv``).
    name: str = "btf_reduction"
    #: The stimuli manifest (written by ``make stimuli``), relative to the project root.
    manifest: str = "out/default/manifest.csv"
    #: Sessions the stimuli are split into (the paper: two); no stimulus is in two sessions.
    sessions: int = field(default=2, metadata=check(lo=1, hi=100))
    #: Mixed into the seed of every participant's order; change it to draw new orders
    #: for the same participant ids (e.g. a replication).
    seed_salt: str = ""
    #: Where the session files go, relative to the project root.
    results_dir: str = "results"
    #: Identical-pair catch trials (the reference image on both sides, recorded with
    #: ``trial_type = catch``, ``eps = 0``) per material/object/illumination condition,
    #: spread over the sessions.  They measure the guess rate γ; off in the paper.
    catch_per_condition: int = field(default=0, metadata=check(lo=0, hi=20))
    #: Practice trials at the start of every session (``trial_type = practice``),
    #: drawn from the stimuli; analysis leaves them out.  Off in the paper.
    practice_trials: int = field(default=0, metadata=check(lo=0, hi=50))
    #: ``constant``: the paper's design, every manifest stimulus once per participant;
    #: ``adaptive``: QUEST+ chooses each trial's ε from the manifest's levels of its
    #: condition ([adaptive]; :mod:`experiment.adaptive`).
    design: str = field(default="constant", metadata=check(choices=DESIGNS))
    #: The adaptive design's main trials per participant over all conditions and sessions
    #: (120 over 40 conditions: 3 each, half the constant design's; README "Adaptive design"),
    #: catch and practice trials not counted.
    trials_per_observer: int = field(default=120, metadata=check(lo=1, hi=100000))

    def __post_init__(self):
        if not SAFE_NAME.fullmatch(self.name):
            raise ConfigError(f"experiment.name: expected letters, digits, '-' or '_' "
                              f"(it is part of the result file names), got {self.name!r}")


@dataclass(frozen=True)
class AdaptiveSection:
    """The QUEST+ posteriors of the adaptive design (:mod:`experiment.adaptive`): a grid over
    the parameters of ψ (equations 3–4).  α is geometric from ``alpha_min`` to
    ``alpha_max``; wide enough that the prior, not the grid, bounds the thresholds."""
    alpha_min: float = field(default=0.5, metadata=check(lo=0.0, lo_open=True))
    alpha_max: float = field(default=40.0, metadata=check(lo=0.0, lo_open=True))
    alpha_n: int = field(default=24, metadata=check(lo=2, hi=400))
    beta: tuple[float, ...] = field(default=(1.5, 2.5, 4.0), metadata=check(lo=0.0, lo_open=True, nonempty=True))
    gamma: tuple[float, ...] = field(default=(0.01, 0.05, 0.15), metadata=check(lo=0.0, hi=1.0, nonempty=True))
    lam: tuple[float, ...] = field(default=(0.01, 0.05), metadata=check(lo=0.0, hi=1.0, nonempty=True))
    #: What the next ε minimises after one more answer: ``threshold``, the posterior variance of
    #: log ε̂25 (QUEST+ with a marginal target); ``entropy``, the whole posterior's entropy.
    target: str = field(default="threshold", metadata=check(choices=ADAPTIVE_TARGETS))
    #: ``pooled``: a participant's posterior of a condition starts at the likelihood of the answers
    #: the other participants in the results folder gave there (snapshot at the first session,
    #: kept beside the session files); ``uniform``: a flat prior over the grid.
    prior: str = field(default="pooled", metadata=check(choices=ADAPTIVE_PRIORS))
    #: The power of the earlier participants' likelihood in the pooled prior (1: as if one's own).
    prior_weight: float = field(default=1.0, metadata=check(lo=0.0, hi=1.0, lo_open=True))

    def __post_init__(self):
        if self.target == "threshold" and (max(self.gamma) >= 0.25 or max(self.lam) >= 0.75):
            raise ConfigError(f"adaptive: target = \"threshold\" needs every gamma < 0.25 and lam < 0.75 (psi "
                              f"must cross 0.25), got gamma {list(self.gamma)}, lam {list(self.lam)}")
        if self.alpha_max <= self.alpha_min:
            raise ConfigError(f"adaptive.alpha_max ({self.alpha_max}) must exceed adaptive.alpha_min "
                              f"({self.alpha_min})")
        if max(self.gamma) + max(self.lam) >= 1.0:
            raise ConfigError(f"adaptive: the largest gamma + lam must be < 1, got "
                              f"{max(self.gamma) + max(self.lam)}")


@dataclass(frozen=True)
class DisplaySection:
    """The display of Section 6.  Recorded in every data file; checked against the window."""
    width_px: int = field(default=1600, metadata=check(lo=1, hi=16384))
    height_px: int = field(default=1200, metadata=check(lo=1, hi=16384))
    refresh_hz: float = field(default=60.0, metadata=check(lo=1.0, hi=1000.0))
    #: Gamma of the calibrated display.  Only recorded: the stimuli are sRGB PNGs made
    #: for a gamma-2.2 display, so the runner never calls setGamma (that would linearise).
    gamma: float = field(default=2.2, metadata=check(lo=0.1, hi=10.0))
    viewing_distance_m: float = field(default=0.9, metadata=check(lo=0.01, lo_open=True))
    #: Visible width of the screen (a 20.1" 4:3 panel is about 40.6 cm wide).
    screen_width_cm: float = field(default=40.6, metadata=check(lo=0.1))
    #: Visual angle of one object (the paper: about 9°); recorded for the analysis.
    object_deg: float = field(default=9.0, metadata=check(lo=0.0, lo_open=True, hi=180.0))
    fullscreen: bool = True
    #: Screen index for multi-monitor setups (0 = the first).
    screen: int = field(default=0, metadata=check(lo=0))
    #: Background ("dark gray" in the paper), 8-bit sRGB, the same as the stimuli's.
    background_rgb255: tuple[int, ...] = field(default=(51, 51, 51), metadata=check(lo=0, hi=255))
    text_rgb255: tuple[int, ...] = field(default=(220, 220, 220), metadata=check(lo=0, hi=255))
    text_height_px: int = field(default=28, metadata=check(lo=4, hi=400))
    #: Horizontal gap between the two images, px (two 800 px images fill 1600 px).
    gap_px: int = field(default=0, metadata=check(lo=0))
    #: A neutral grey strip this wide over the seam where the two images meet (each shows
    #: another part of the environment, so their edges make a visible seam); it covers
    #: background only (the runner checks the manifest's ``object_margin_px``), and the
    #: images stay at native size and position.  0 = none.
    seam_strip_px: int = field(default=16, metadata=check(lo=0, hi=1000))
    seam_strip_rgb255: tuple[int, ...] = field(default=(51, 51, 51), metadata=check(lo=0, hi=255))
    #: Measure the frame rate when the window opens and warn when it is off by more
    #: than 1 Hz (about 1 s; meaningless under a virtual display such as Xvfb).
    measure_refresh: bool = True

    def __post_init__(self):
        for name in ("background_rgb255", "text_rgb255", "seam_strip_rgb255"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"display.{name}: expected 3 values (R, G, B), "
                                  f"got {list(getattr(self, name))!r}")

    @property
    def seam_strip_reach_px(self) -> int:
        """How far the seam strip reaches into each image, px: it is centred on the seam, so
        half of what the gap between the images leaves of it (0: no strip)."""
        return max(0, math.ceil((self.seam_strip_px - self.gap_px) / 2))

    @property
    def frame_s(self) -> float:
        return 1.0 / self.refresh_hz

    @property
    def pixels_per_degree(self) -> float:
        """Pixels per degree of visual angle at the screen centre (about 63 for the paper's setup)."""
        px_per_cm = self.width_px / self.screen_width_cm
        cm_per_deg = 2.0 * self.viewing_distance_m * 100.0 * math.tan(math.radians(0.5))
        return px_per_cm * cm_per_deg


@dataclass(frozen=True)
class TimingSection:
    #: Longest time to answer; then the answer is recorded as "no" with timed_out = 1.
    timeout_s: float = field(default=10.0, metadata=check(lo=0.0, lo_open=True))
    #: Blank pause between two stimuli (the next images are loaded meanwhile).
    pause_s: float = field(default=2.0, metadata=check(lo=0.0))
    #: How long the closing "thank you" screen stays.
    end_s: float = field(default=3.0, metadata=check(lo=0.0))


@dataclass(frozen=True)
class KeysSection:
    """Key names as PsychoPy's keyboard reports them ("y", "left", "space", "escape")."""
    yes: tuple[str, ...] = field(default=("y",), metadata=check(nonempty=True))
    no: tuple[str, ...] = field(default=("n",), metadata=check(nonempty=True))
    #: Pauses the session at any time and asks whether to quit.
    quit: str = "escape"
    #: On the pause screen: confirms quitting (answers so far are saved) ...
    confirm_quit: str = "q"
    #: ... or goes on (the trial on screen is shown again after the pause).
    resume: str = "space"
    #: Starts the session from the instructions screen.
    start: str = "space"

    def __post_init__(self):
        response = list(self.yes) + list(self.no)
        if len(set(response)) != len(response):
            raise ConfigError(f"keys: a key is both yes and no (or listed twice): "
                              f"yes = {list(self.yes)}, no = {list(self.no)}")
        for name in ("quit", "confirm_quit", "resume", "start"):
            if not getattr(self, name):
                raise ConfigError(f"keys.{name}: expected a key name, got ''")
        if self.quit in response:
            raise ConfigError(f"keys.quit: {self.quit!r} is also an answer key")
        if self.start == self.quit:
            raise ConfigError(f"keys.start and keys.quit are the same key {self.quit!r}")
        if self.confirm_quit == self.resume:
            raise ConfigError(f"keys.confirm_quit and keys.resume are the same key {self.resume!r}")


@dataclass(frozen=True)
class TextSection:
    question: str = QUESTION
    #: Under the question on every trial screen: which key answers what ("" = none).
    #: {yes} and {no} are filled in.
    keys_reminder: str = "{yes} = yes        {no} = no"
    #: Shown before the first trial; {question} {yes} {no} {timeout} {start} are filled in.
    instructions: str = INSTRUCTIONS
    practice_done: str = "The practice is over. Press {start} to begin the experiment."
    paused: str = "Paused. Press {confirm_quit} to stop the session (answers so far are saved) " \
                  "or {resume} to go on."
    done: str = "The session is complete. Thank you!"


@dataclass(frozen=True)
class WeibullParams:
    """ψ(ε) = γ + (1 − γ − λ)(1 − exp(−(ε/α)^β)), equations 3–4 of the paper.

    In a per-condition override a key left out inherits the [simulate] default.
    """
    alpha: float = field(default=float("nan"), metadata=check(lo=0.0, lo_open=True))
    beta: float = field(default=float("nan"), metadata=check(lo=0.0, lo_open=True))
    gamma: float = field(default=float("nan"), metadata=check(lo=0.0, hi=1.0))
    lam: float = field(default=float("nan"), metadata=check(lo=0.0, hi=1.0))


@dataclass(frozen=True)
class SimulateSection:
    """Simulated observers (``experiment simulate``): known psychometric functions."""
    participants: int = field(default=11, metadata=check(lo=1, hi=10000))
    #: Seed of the responses and of the observers' parameters.
    seed: int = field(default=1, metadata=check(lo=0))
    #: weibull (parameters below) or image (an S-CIELAB observer that looks at the
    #: stimulus images, experiment/image_observer.py, configured in ``observer_config``).
    model: str = "weibull"
    #: The image observer's own settings (metric, population, cache), relative to the
    #: project root; its display geometry is taken from [display] here.
    observer_config: str = "config/observer.toml"
    #: Participant ids are PREFIX01, PREFIX02, ...
    prefix: str = "sim"
    #: Where simulated session files go (kept apart from real observers' results).
    out_dir: str = "results/simulated"
    #: Default psychometric function of every condition.
    alpha: float = field(default=9.0, metadata=check(lo=0.0, lo_open=True))
    beta: float = field(default=3.0, metadata=check(lo=0.0, lo_open=True))
    gamma: float = field(default=0.05, metadata=check(lo=0.0, hi=1.0))
    lam: float = field(default=0.02, metadata=check(lo=0.0, hi=1.0))
    #: Between-observer spread: each observer's α is multiplied by exp(N(0, alpha_spread²)).
    alpha_spread: float = field(default=0.2, metadata=check(lo=0.0))
    #: Overrides per condition: a key is a material ("alu") or material/object/illumination
    #: ("alu/sphere/point"); the more specific wins.
    conditions: dict[str, WeibullParams] = field(default_factory=dict)
    #: Response times: log-normal with this median and log-sd; an rt beyond the timeout
    #: is a timeout, recorded as "no" as in the real runner.
    rt_median_s: float = field(default=1.5, metadata=check(lo=0.0, lo_open=True))
    rt_sigma: float = field(default=0.5, metadata=check(lo=0.0))

    def __post_init__(self):
        if not SAFE_NAME.fullmatch(self.prefix + "01"):
            raise ConfigError(f"simulate.prefix: expected letters, digits, '-' or '_', got {self.prefix!r}")
        for key, p in self.conditions.items():
            if key.count("/") not in (0, 2) or not all(key.split("/")):
                raise ConfigError(f"simulate.conditions.{key}: expected a material or "
                                  f"material/object/illumination")
            g = self.gamma if math.isnan(p.gamma) else p.gamma
            lam = self.lam if math.isnan(p.lam) else p.lam
            if g + lam >= 1.0:
                raise ConfigError(f"simulate.conditions.{key}: gamma + lam must be < 1, got {g + lam}")
        if self.gamma + self.lam >= 1.0:
            raise ConfigError(f"simulate: gamma + lam must be < 1, got {self.gamma + self.lam}")

    def params_for(self, material: str, object: str, illumination: str) -> tuple[float, float, float, float]:
        """(α, β, γ, λ) of one condition: the default, then the material, then the full key."""
        out = {"alpha": self.alpha, "beta": self.beta, "gamma": self.gamma, "lam": self.lam}
        for key in (material, f"{material}/{object}/{illumination}"):
            p = self.conditions.get(key)
            if p is not None:
                out.update({k: v for k, v in asdict(p).items() if not math.isnan(v)})
        return out["alpha"], out["beta"], out["gamma"], out["lam"]


@dataclass(frozen=True)
class ExperimentConfig:
    experiment: ExperimentSection = ExperimentSection()
    display: DisplaySection = DisplaySection()
    timing: TimingSection = TimingSection()
    keys: KeysSection = KeysSection()
    text: TextSection = TextSection()
    simulate: SimulateSection = SimulateSection()
    adaptive: AdaptiveSection = AdaptiveSection()
    #: The file this was read from (for messages); not a TOML key.
    source: str = field(default="<defaults>", metadata={"internal": True})

    def resolve(self, path: str) -> Path:
        """A path from the config, relative to the project root (the folder above config/)."""
        return resolve_path(self.source, path)

    @property
    def manifest_path(self) -> Path:
        return self.resolve(self.experiment.manifest)

    @property
    def results_path(self) -> Path:
        return self.resolve(self.experiment.results_dir)

    def schedule_key(self) -> str:
        """Hash of the settings that shape a participant's trial order (see schedule.py)."""
        e = self.experiment
        blob = json.dumps({"sessions": e.sessions, "seed_salt": e.seed_salt,
                           "catch_per_condition": e.catch_per_condition,
                           "practice_trials": e.practice_trials}, sort_keys=True)
        if e.design == "adaptive":               # the constant design keeps its old orders
            blob += json.dumps({"design": e.design, "trials_per_observer": e.trials_per_observer,
                                "adaptive": asdict(self.adaptive)}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()


def load_experiment_config(path=None) -> ExperimentConfig:
    """Read and validate ``config/experiment.toml`` (or ``path``)."""
    return load_toml(ExperimentConfig, Path(path) if path is not None else DEFAULT_EXPERIMENT_CONFIG)
