"""``manifest.csv``: one row per stimulus pair, the contract between stimuli, experiment and analysis.

``make stimuli`` writes it beside the rendered images; the experiment runner reads it
to build its trial schedule and check the images before a session; the analysis reads
it for the condition of each trial and for σ1–σ3 (Table 1) of each material.

A row describes a pair of any two images plus its condition columns
(docs/architecture.md, "File contracts"): the main experiment of Section 6 has
``pair_kind = "reduction"`` (full data against the BTF reduced at ``eps``), the
compression experiment of Section 9 (Figure 13) has ``pair_kind = "compression"``
(LPCA against LPCA+).  Image paths are relative to the manifest's folder.

The columns are written and read by the one typed-CSV mechanism
(:mod:`stimuli.typed_csv`); importing this module pulls in no renderer, and pandas
only when a manifest is read.
"""
from __future__ import annotations

from pathlib import Path

from stimuli.files import atomic_write_text, inputs_key
from stimuli.typed_csv import Column, Table, TableError

PAIR_KINDS = ("reduction", "compression", "identical")

#: The columns, in file order.  ``required=False`` columns may be empty.
COLUMNS: tuple[Column, ...] = (
    Column("stimulus_id", str, "unique id of the pair, e.g. sphere-point-alu-eps06", unique=True),
    Column("pair_kind", str, "reduction | compression | identical", allowed=PAIR_KINDS),
    Column("material", str, "material name (recipe or data set)"),
    Column("object", str, "sphere | tablecloth | bunny | ..."),
    Column("illumination", str, "point | grace | grassplain | a probe name"),
    Column("eps", float, "reduction threshold ε in L* units (0 for the full data itself)"),
    Column("reference_png", str, "the full-data image (8-bit sRGB), relative to the manifest"),
    Column("test_png", str, "the reduced (or compressed) image, relative to the manifest"),
    Column("reference_exr", str, "linear render of the reference", required=False),
    Column("test_exr", str, "linear render of the test image", required=False),
    Column("width", int, "image width in pixels (both images)"),
    Column("height", int, "image height in pixels (both images)"),
    Column("k", int, "images preserved by the substitution index at eps (Table 2)"),
    Column("n_images", int, "ni*nv images of the full BTF"),
    Column("sigma1", float, "σ1, variance of L* over x,y,i,v (Table 1), L*²"),
    Column("sigma2", float, "σ2, mean over pixels of the variance over (i,v), L*²"),
    Column("sigma3", float, "σ3, mean over images of the spatial variance, L*²"),
    Column("exposure", float, "scale applied to both linear renders before the sRGB curve"),
    Column("btf_hash", str, "content hash of the material's BTF"),
    Column("index_hash", str, "hash of the substitution index used (empty for eps 0)", required=False),
    Column("scene_hash", str, "hash of the scene geometry and lights"),
    Column("reference_sha256", str, "SHA-256 of the reference PNG file"),
    Column("test_sha256", str, "SHA-256 of the test PNG file"),
    # The realised difference of the pair (what the ε actually did to this stimulus):
    Column("lstar_error", float, "mean |L*| error of the reduced BTF against the full one over all "
           "images and texels (eq. 2), L*; empty where the pair is not a substitution", required=False),
    Column("delta_e", float, "mean CIE 1976 ΔE*ab of the displayed pair (8-bit sRGB decoded, D65) "
           "over the pixels fully on the object", required=False),
    Column("clipped_reference", float, "share of the reference's object pixels with a clipped "
           "channel at the scene's exposure", required=False),
    Column("clipped_test", float, "share of the test image's object pixels with a clipped channel",
           required=False),
    Column("object_margin_px", int, "columns at the left and right edges of both images that the "
           "object does not touch (the fewer side): room for the seam strip", required=False),
)
NAMES = tuple(c.name for c in COLUMNS)


class ManifestError(TableError):
    """A manifest that cannot be used; the message names file, row and column."""


#: The manifest's contract.  Columns may come in any order, and other columns are
#: ignored: nothing appends to a manifest, it is always written whole.
TABLE = Table(COLUMNS, ManifestError, "manifest", extra_columns=True, ordered=False)


def to_csv(rows) -> str:
    """The manifest text of ``rows`` (dicts with at least the required columns)."""
    return TABLE.text(rows)


def write_manifest(path, rows) -> Path:
    """Write ``rows`` to ``path`` atomically (temporary name, then rename)."""
    return atomic_write_text(path, to_csv(rows))


def manifest_key(rows) -> str:
    """The key of the manifest of ``rows``: a hash of its text, so a build rewrites
    ``manifest.csv`` only when a row changed (:func:`stimuli.files.keyed_output`)."""
    return inputs_key("manifest", to_csv(rows))


def read_manifest(path) -> list[dict]:
    """Read and validate a manifest; values come back typed, paths stay relative.

    Raises :class:`ManifestError` naming the file, the row (1 = first data row)
    and the column of the first problem.
    """
    return TABLE.read(path)


def falling_steps(rows, column: str, by=("object", "illumination", "material")) -> list[tuple]:
    """Where ``column`` falls as ε rises: a psychometric function assumes the
    difference grows with ε, so each fall is a condition to look at before anyone is tested.

    Parameters
    ----------
    rows : iterable of dict
        Manifest rows (``pair_kind = "reduction"`` ones are used).
    column : str
        A realised-difference column, e.g. ``delta_e`` or ``lstar_error``.
    by : tuple of str
        The columns that make one condition (``("material",)`` for the BTF's own error).

    Returns
    -------
    list of (condition tuple, eps_low, eps_high, value_low, value_high)
        In manifest order, one entry per step of ascending ε whose value falls.
    """
    series: dict = {}
    for r in rows:
        if r.get("pair_kind") == "reduction" and r.get(column) is not None:
            series.setdefault(tuple(r[c] for c in by), {})[float(r["eps"])] = float(r[column])
    out = []
    for cond, vals in series.items():
        eps = sorted(vals)
        out += [(cond, a, b, vals[a], vals[b]) for a, b in zip(eps, eps[1:]) if vals[b] < vals[a]]
    return out


def image_path(manifest_path, relative: str) -> Path:
    """The absolute path of an image named in the manifest at ``manifest_path``."""
    return Path(manifest_path).resolve().parent / relative

