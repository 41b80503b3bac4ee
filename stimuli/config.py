"""Project configuration: the stimuli schema of ``config/default.toml``.

Each TOML table maps to a frozen dataclass below; every field declares its
type and, where it has one, its admissible range (:func:`stimuli.configfile.check`).
The file is read and validated by :func:`stimuli.configfile.load_toml`, the one
loader of every package's configuration: an unknown key, a wrong type or an
impossible value is a :class:`stimuli.configfile.ConfigError` whose message
names the file, the dotted key and what was expected, e.g.::

    config/default.toml: quantize.eps[2]: expected a number >= 0, got -3
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from stimuli.configfile import check, load_toml, resolve_path
from stimuli.materials.directions import DIRECTION_SETS

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "config" / "default.toml"

#: How the colour channels of a measured material's OpenEXR images are read
#: (:func:`stimuli.materials.readers.utia.decode_exr`): ``"auto"`` lets the header
#: decide where it says (channels X, Y, Z; a ``chromaticities`` attribute) and takes
#: the layout's convention where it is silent (UTIA: CIE XYZ, D65); ``"xyz"`` and
#: ``"linear_srgb"`` take channels R, G, B as CIE XYZ or as linear sRGB whatever
#: the header says (channels named X, Y, Z are XYZ in every case).
EXR_COLOUR = ("auto", "xyz", "linear_srgb")


@dataclass(frozen=True)
class OutputConfig:
    #: Where results (statistics tables, figures, stimuli) are written.
    dir: str = "out"
    #: Where content-addressed intermediate results (BTF caches, indices) live.
    cache_dir: str = "cache"


@dataclass(frozen=True)
class MaterialsConfig:
    #: Recipe names of :mod:`stimuli.materials.synth.recipes` or paths to real BTF data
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
    #: The direction set synthetic recipes are traced on, for light and view: "ubo81" (the
    #: 81 directions of the paper's Figure 3) or "spiral151" (151 directions on a spiral,
    #: the count of the Bonn 2014 database; :data:`stimuli.materials.directions.DIRECTION_SETS`).
    directions: str = field(default="ubo81", metadata=check(choices=tuple(DIRECTION_SETS)))
    #: Supersampling per texel side when synthesising.
    supersample: int = field(default=2, metadata=check(lo=1, hi=8))
    #: Seed of the synthetic micro-geometry; materials are deterministic for it.
    seed: int = field(default=2008, metadata=check(lo=0))
    #: Storage type of the BTF cache.
    dtype: str = field(default="float32", metadata=check(choices=("float32", "float16")))
    #: Colour of the OpenEXR images of real (UTIA) materials: one of :data:`EXR_COLOUR`.
    exr_colour: str = field(default="auto", metadata=check(choices=EXR_COLOUR))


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
    #: The reduction: "table2" (the paper's, each ε from scratch) or "nested" (the preserved
    #: set at each larger ε is a subset of the one at the next smaller ε; see
    #: :mod:`stimuli.reduction.substitution`).
    method: str = field(default="table2", metadata=check(choices=("table2", "nested")))
    #: The L* stack of the similarity: "float32" in memory, or "float16" memory-mapped on
    #: disk (half the bytes, for real-scale BTFs; A within 0.0625 L* of the float32 one).
    lstar: str = field(default="float32", metadata=check(choices=("float32", "float16")))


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
    #: Exposure, one per scene (:mod:`stimuli.render.tonemap`): the mean luminance of the
    #: scene's materials maps to ``exposure_key`` unless the ``exposure_percentile``-th
    #: percentile of some material's brightest channel would then exceed 1 (it maps to 1).
    exposure_key: float = field(default=0.3, metadata=check(lo=0.0, lo_open=True))
    exposure_percentile: float = field(default=97.0, metadata=check(lo=50.0, hi=100.0))
    #: Largest share of a stimulus's object pixels with a clipped channel; a render above it is refused.
    max_clipped: float = field(default=0.05, metadata=check(lo=0.0, hi=1.0))
    #: Mip levels: prefilter texels below half a "sample" spacing (default: keeps a render
    #: within mean ΔE 0.3 of the full-resolution one) or below half a "pixel" (4× less upload
    #: from 2 texels per pixel on, at ~1.4 mean ΔE there; :func:`stimuli.render.drlookup.mip_level`).
    prefilter: str = field(default="sample", metadata=check(choices=("sample", "pixel")))
    #: Largest upload of BTF images at a time, GB (0: no limit); above it a render is shaded
    #: in groups of light directions, each uploaded alone (:func:`stimuli.render.shade.shade_in_groups`).
    max_upload_gb: float = field(default=0.0, metadata=check(lo=0.0))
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
    #: Use an s that analyze marked degenerate all the same (as ``--accept-degenerate``).
    accept_degenerate: bool = False
    #: Scene of the Figure 14 panel and of the ΔE on rendered stimuli.
    scene: str = "tablecloth/point"
    #: Scenes of the LPCA-vs-LPCA+ pairs in the manifest (Figure 13's experiment).
    experiment_scenes: tuple[str, ...] = ("sphere/point", "sphere/grace", "sphere/grassplain")
    #: Half-angle around the specular direction of the sampling summary (Figure 15), degrees.
    near_specular_deg: float = field(default=30.0, metadata=check(lo=0.0, lo_open=True, hi=180.0))


@dataclass(frozen=True)
class ClusterConfig:
    """Where ``stimuli make`` runs its tasks (:mod:`stimuli.cluster`, :mod:`stimuli.build`)."""
    #: Address of a running Dask scheduler (``tcp://HOST:8786``); "" = a LocalCluster on this
    #: machine, started only when there is work for it.
    scheduler: str = ""
    #: Workers of the LocalCluster: 0 = one per core (fewer where the largest task would not
    #: fit in a worker's share of the memory); 1 = no cluster, every stage in this process,
    #: one after the other (the serial build).
    workers: int = field(default=0, metadata=check(lo=0, hi=4096))
    #: Memory of each LocalCluster worker in GB, its ``MEMORY`` resource and the limit its
    #: nanny enforces (0 = this machine's memory divided among the workers).
    memory_gb: float = field(default=0.0, metadata=check(lo=0.0))
    #: Threads of drjit and numba per task (0 = a LocalCluster worker's share of the cores;
    #: on a scheduler's workers, a worker's cores divided by its task slots).
    threads: int = field(default=0, metadata=check(lo=0, hi=4096))


@dataclass(frozen=True)
class Config:
    output: OutputConfig = OutputConfig()
    materials: MaterialsConfig = MaterialsConfig()
    statistics: StatisticsConfig = StatisticsConfig()
    quantize: QuantizeConfig = QuantizeConfig()
    render: RenderConfig = RenderConfig()
    compress: CompressConfig = CompressConfig()
    cluster: ClusterConfig = ClusterConfig()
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


def load_config(path=None) -> Config:
    """Read and validate a TOML configuration (the default one if ``path`` is None)."""
    return load_toml(Config, Path(path) if path is not None else DEFAULT_CONFIG)
