"""Project configuration: TOML files under ``config/`` → typed, validated objects.

This is the one place where settings are read.  Each TOML table maps to a
frozen dataclass below; every field declares its type and, where it has one,
its admissible range.  An unknown key, a wrong type or an impossible value is a
:class:`ConfigError` whose message names the file, the dotted key and what was
expected, e.g.::

    config/default.toml: quantize.eps[2]: expected a number >= 0, got -3

Later parts of the project add their own tables here (``render``,
``experiment``, ``analysis``) in the same style.
"""
from __future__ import annotations

import dataclasses
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "config" / "default.toml"


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message says where and why."""


def check(lo=None, hi=None, lo_open=False, choices=None, nonempty=False):
    """Field metadata: bounds (inclusive unless ``lo_open``) or allowed values."""
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "nonempty": nonempty}


@dataclass(frozen=True)
class OutputConfig:
    #: Where results (statistics tables, figures, stimuli) are written.
    dir: str = "out"
    #: Where content-addressed intermediate results (BTF caches, indices) live.
    cache_dir: str = "cache"


@dataclass(frozen=True)
class MaterialsConfig:
    #: Recipe names of :mod:`stimuli.synth.recipes` or paths to real BTF data
    #: (a UBO2003 folder/zip, a UTIA folder, or a ``.btf`` cache folder).
    names: tuple[str, ...] = field(default=("alu", "corduroy", "fabric_dark", "leather_dark",
                                            "leather_light", "impalla", "wood_dark", "wool"),
                                   metadata=check(nonempty=True))
    #: Validation set (paper, Section 8).
    validation: tuple[str, ...] = ()
    #: Spatial size of synthetic materials, in texels (square).
    size: int = field(default=64, metadata=check(lo=1, hi=4096))
    #: Directions per ring kept of the 81 (0 = all 81).  Small values for tests.
    per_ring: int = field(default=0, metadata=check(lo=0, hi=24))
    #: Supersampling per texel side when synthesising.
    supersample: int = field(default=2, metadata=check(lo=1, hi=8))
    #: Seed of the synthetic micro-geometry; materials are deterministic for it.
    seed: int = field(default=2008, metadata=check(lo=0))
    #: Storage type of the BTF cache.
    dtype: str = field(default="float32", metadata=check(choices=("float32", "float16")))


@dataclass(frozen=True)
class StatisticsConfig:
    #: Images per streaming chunk (bounds the float64 working memory).
    chunk_images: int = field(default=256, metadata=check(lo=1))


@dataclass(frozen=True)
class QuantizeConfig:
    #: Luminance-difference thresholds ε in L* units (Section 5, Figure 4).
    eps: tuple[float, ...] = field(default=(3.0, 6.0, 9.0, 12.0, 15.0, 18.0),
                                   metadata=check(lo=0.0, nonempty=True))
    #: View-distance limit η of hemiDist (default 0.8 ≈ 47°).
    eta: float = field(default=0.8, metadata=check(lo=0.0, hi=2.0))


@dataclass(frozen=True)
class RenderConfig:
    """Stimulus rendering (Section 6; :mod:`stimuli.render`)."""
    #: Mitsuba variant: "auto" (CUDA when a GPU is present, else LLVM) or a name.
    variant: str = field(default="auto", metadata=check(choices=(
        "auto", "llvm_ad_rgb", "cuda_ad_rgb", "llvm_rgb", "cuda_rgb")))
    #: Scenes as "object/illumination"; the paper's five by default.
    scenes: tuple[str, ...] = field(default=("sphere/point", "sphere/grace", "sphere/grassplain",
                                             "tablecloth/grassplain", "bunny/grassplain"),
                                    metadata=check(nonempty=True))
    #: Image size in pixels (the paper: 800 × 800).
    width: int = field(default=800, metadata=check(lo=8, hi=8192))
    height: int = field(default=800, metadata=check(lo=8, hi=8192))
    #: Sub-pixels per pixel side (anti-aliasing; 2 → 2×2 samples, box filter).
    supersample: int = field(default=2, metadata=check(lo=1, hi=16))
    #: BTF tiles per unit UV (4/π: 8 tiles around the sphere's equator).
    uv_scale: float = field(default=1.2732395447351628, metadata=check(lo=0.0, lo_open=True))
    #: Fraction of the image width the object's bounding sphere spans.
    object_fraction: float = field(default=0.7, metadata=check(lo=0.05, hi=1.0))
    #: Directional lights per environment (the paper: 144).
    n_lights: int = field(default=144, metadata=check(lo=1, hi=100000))
    #: Height of the procedural environment maps, pixels (width = 2 × height).
    env_height: int = field(default=128, metadata=check(lo=4, hi=8192))
    #: The point light's elevation above the view direction, degrees.
    point_light_elevation: float = field(default=8.0, metadata=check(lo=0.0, hi=80.0))
    #: Display grey (sRGB value in [0, 1]) of the point-light background.
    background: float = field(default=0.2, metadata=check(lo=0.0, hi=1.0))
    #: Exposure: the object's mean luminance maps to ``exposure_key`` unless its
    #: ``exposure_percentile``-th percentile would then exceed 1 (it maps to 1).
    exposure_key: float = field(default=0.3, metadata=check(lo=0.0, lo_open=True))
    exposure_percentile: float = field(default=99.0, metadata=check(lo=50.0, hi=100.0))
    #: Also write the linear render as EXR beside each PNG.
    exr: bool = True
    #: Thumbnail size of the contact sheet, pixels.
    thumbnail: int = field(default=96, metadata=check(lo=16, hi=800))


@dataclass(frozen=True)
class CompressConfig:
    """``stimuli compress`` (Section 9: LPCA vs LPCA+, Table 4, Figures 13-15)."""
    #: Clusters and PCA components per cluster (the paper: 5 and 10).
    r: int = field(default=5, metadata=check(lo=1, hi=256))
    c: int = field(default=10, metadata=check(lo=0))
    #: Upper bound on refit-and-reassign iterations of the local PCA.
    max_iter: int = field(default=50, metadata=check(lo=0))
    #: Seed of the k-means++ initialisation.
    seed: int = field(default=0, metadata=check(lo=0))
    #: Storage type of the per-texel PCA weights.
    weights: str = field(default="float32", metadata=check(choices=("float32", "float16")))
    #: Threshold ε (L*) when neither --eps nor --scaling nor ``scaling`` is given.
    eps: float = field(default=6.0, metadata=check(lo=0.0))
    #: Scaling file of the analysis (εσ = s·σ3, capped); "" = use ``eps``.
    scaling: str = ""
    #: Illumination of the scaling file to use; "" = the mean over its illuminations.
    illumination: str = ""
    #: Scene of the Figure 14 panel and of the ΔE on rendered stimuli.
    scene: str = "tablecloth/point"
    #: Scenes of the LPCA-vs-LPCA+ pairs in the manifest (Figure 13's experiment).
    experiment_scenes: tuple[str, ...] = ("sphere/point", "sphere/grace", "sphere/grassplain")
    #: Half-angle around the specular direction of the sampling summary (Figure 15), degrees.
    near_specular_deg: float = field(default=30.0, metadata=check(lo=0.0, lo_open=True, hi=180.0))


@dataclass(frozen=True)
class Config:
    output: OutputConfig = OutputConfig()
    materials: MaterialsConfig = MaterialsConfig()
    statistics: StatisticsConfig = StatisticsConfig()
    quantize: QuantizeConfig = QuantizeConfig()
    render: RenderConfig = RenderConfig()
    compress: CompressConfig = CompressConfig()
    #: Illumination name → environment map: a procedural map
    #: (``interior_windows``, ``sky_grass``) or an ``.hdr``/``.exr`` file.
    #: ``point`` is always the point light.
    illuminations: dict[str, str] = field(default_factory=lambda: {
        "grace": "interior_windows", "grassplain": "sky_grass"})
    #: The file this was read from (for messages); not a TOML key.
    source: str = field(default="<defaults>", metadata={"internal": True})

    def resolve(self, path: str) -> Path:
        """A path from the config, relative to the project root (the folder above config/)."""
        return resolve_path(self.source, path)


def resolve_path(source: str, path: str, defaults_root: Path | None = None) -> Path:
    """``path`` from a config read from ``source``: absolute paths as they are, relative
    ones against the project root (the folder above ``config/``).  For built-in
    defaults (``source == "<defaults>"``) relative to ``defaults_root``, or as given."""
    p = Path(path)
    if p.is_absolute():
        return p
    if source == "<defaults>":
        return defaults_root / p if defaults_root is not None else p
    return Path(source).resolve().parent.parent / p


# --- loading --------------------------------------------------------------

def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        item = _type_name(typing.get_args(tp)[0]).split(" ", 1)[1]
        return f"a list of {'numbers' if item == 'number' else item + 's'}"
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(
        tp, getattr(tp, "__name__", str(tp)))


def _convert_scalar(value, tp, where: str):
    if tp is bool:
        ok = isinstance(value, bool)
    elif tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif tp is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif tp is str:
        ok = isinstance(value, str)
    else:  # pragma: no cover - a programming error in this module
        raise TypeError(tp)
    if not ok:
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    return value


def _check_value(value, meta: dict, tp, where: str):
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (lo is not None and (value <= lo if meta.get("lo_open") else value < lo)) or \
          (hi is not None and value > hi)
    if isinstance(value, float) and value != value:
        bad = True
    if bad:
        rng = []
        if lo is not None:
            rng.append(f"{'>' if meta.get('lo_open') else '>='} {lo}")
        if hi is not None:
            rng.append(f"<= {hi}")
        raise ConfigError(f"{where}: expected {_type_name(tp)} {' and '.join(rng)}, got {value!r}")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{where}: expected one of {', '.join(map(repr, choices))}, got {value!r}")


def _build(cls, table: dict, where: str):
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        key = f"{where}.{unknown[0]}".lstrip(".")
        raise ConfigError(f"{key}: unknown key (expected one of: {', '.join(fields)})")
    kwargs = {}
    for name, value in table.items():
        f, tp, key = fields[name], hints[name], f"{where}.{name}".lstrip(".")
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _build(tp, value, key)
            continue
        if typing.get_origin(tp) is dict:
            item_tp = typing.get_args(tp)[1]
            if dataclasses.is_dataclass(item_tp):
                # A table of named sub-tables, e.g. per-material overrides
                # ([simulate.conditions.alu] of config/experiment.toml): one dataclass each.
                if not isinstance(value, dict):
                    raise ConfigError(f"{key}: expected a table of tables, got {value!r}")
                kwargs[name] = {k: _build(item_tp, v, f"{key}.{k}") for k, v in value.items()}
                continue
            if not isinstance(value, dict):
                raise ConfigError(f"{key}: expected a table of strings, got {value!r}")
            for k, item in value.items():
                if not isinstance(item, str):
                    raise ConfigError(f"{key}.{k}: expected a string, got {item!r}")
            kwargs[name] = dict(value)
            continue
        meta = dict(f.metadata)
        if typing.get_origin(tp) is tuple:
            if not isinstance(value, list):
                raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")
            if meta.get("nonempty") and not value:
                raise ConfigError(f"{key}: expected a non-empty list")
            item_tp = typing.get_args(tp)[0]
            items = []
            for k, item in enumerate(value):
                item = _convert_scalar(item, item_tp, f"{key}[{k}]")
                _check_value(item, meta, item_tp, f"{key}[{k}]")
                items.append(item)
            kwargs[name] = tuple(items)
        else:
            value = _convert_scalar(value, tp, key)
            _check_value(value, meta, tp, key)
            kwargs[name] = value
    return cls(**kwargs)


def load_toml(cls, path):
    """Read ``path`` as TOML and build the frozen dataclass ``cls`` from it, validated.

    The same rules as :func:`load_config` (unknown keys, types, ranges, NaN), for
    the other parts' configuration roots (``experiment``, ``analysis``).  If
    ``cls`` has a ``source`` field it is set to ``str(path)``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{path}: cannot read configuration ({e.strerror})") from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})") from None
    try:
        obj = _build(cls, table, "")
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    if any(f.name == "source" for f in dataclasses.fields(cls)):
        obj = dataclasses.replace(obj, source=str(path))
    return obj


def load_config(path=None) -> Config:
    """Read and validate a TOML configuration (the default one if ``path`` is None)."""
    return load_toml(Config, Path(path) if path is not None else DEFAULT_CONFIG)
