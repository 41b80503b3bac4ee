"""``manifest.csv``: one row per stimulus pair, the contract between stimuli, experiment and analysis.

``make stimuli`` writes it beside the rendered images; the experiment runner reads it
to build its trial schedule and check the images before a session; the analysis reads
it for the condition of each trial and for σ1–σ3 (Table 1) of each material.

A row describes a pair of any two images plus its condition columns (DESIGN.md,
Clarifications, "Generic pairs"): the main experiment of Section 6 has
``pair_kind = "reduction"`` (full data against the BTF reduced at ``eps``), the
compression experiment of Section 9 (Figure 13) has ``pair_kind = "compression"``
(LPCA against LPCA+).  Image paths are relative to the manifest's folder.

This module is pure Python (csv); importing it pulls in no renderer.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

from stimuli.files import atomic_write_text, file_sha256  # noqa: F401  (file_sha256: the *_sha256 columns)

PAIR_KINDS = ("reduction", "compression", "identical")


@dataclass(frozen=True)
class Column:
    name: str
    type: type
    doc: str
    required: bool = True


#: The columns, in file order.  ``required=False`` columns may be empty.
COLUMNS: tuple[Column, ...] = (
    Column("stimulus_id", str, "unique id of the pair, e.g. sphere-point-alu-eps06"),
    Column("pair_kind", str, "reduction | compression | identical"),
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
)
NAMES = tuple(c.name for c in COLUMNS)
_BY_NAME = {c.name: c for c in COLUMNS}


class ManifestError(ValueError):
    """A manifest that cannot be used; the message names file, row and column."""


def _format(value, col: Column) -> str:
    if value is None or value == "":
        if col.required:
            raise ManifestError(f"column {col.name!r}: a value is required")
        return ""
    if col.type is float:
        v = float(value)
        if not math.isfinite(v):
            raise ManifestError(f"column {col.name!r}: expected a finite number, got {value!r}")
        return repr(v)
    if col.type is int:
        return str(int(value))
    return str(value)


def to_csv(rows) -> str:
    """The manifest text of ``rows`` (dicts with at least the required columns)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(NAMES)
    seen = set()
    for r, row in enumerate(rows, start=1):
        unknown = sorted(set(row) - set(NAMES))
        if unknown:
            raise ManifestError(f"row {r}: unknown column {unknown[0]!r}")
        if row["stimulus_id"] in seen:
            raise ManifestError(f"row {r}: duplicate stimulus_id {row['stimulus_id']!r}")
        seen.add(row["stimulus_id"])
        w.writerow([_format(row.get(c.name), c) for c in COLUMNS])
    return buf.getvalue()


def write_manifest(path, rows) -> Path:
    """Write ``rows`` to ``path`` atomically (temporary name, then rename)."""
    return atomic_write_text(path, to_csv(rows))


def _parse(text: str, col: Column, where: str):
    if text == "":
        if col.required:
            raise ManifestError(f"{where}: empty, expected {col.doc}")
        return None
    if col.type is str:
        return text
    try:
        v = col.type(text)
    except ValueError:
        kind = "an integer" if col.type is int else "a number"
        raise ManifestError(f"{where}: expected {kind}, got {text!r}") from None
    if col.type is float and not math.isfinite(v):
        raise ManifestError(f"{where}: expected a finite number, got {text!r}")
    return v


def read_manifest(path) -> list[dict]:
    """Read and validate a manifest; values come back typed, paths stay relative.

    Raises :class:`ManifestError` naming the file, the row (1 = first data row)
    and the column of the first problem.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ManifestError(f"{path}: cannot read manifest ({e.strerror})") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise ManifestError(f"{path}: empty file, expected a header row") from None
    missing = [n for n in NAMES if n not in header]
    if missing:
        raise ManifestError(f"{path}: header lacks column(s) {', '.join(missing)}")
    rows, seen = [], {}
    for r, values in enumerate(reader, start=1):
        if not values:
            continue
        if len(values) != len(header):
            raise ManifestError(f"{path}: row {r}: {len(values)} fields, expected {len(header)}")
        raw = dict(zip(header, values))
        row = {}
        for name in NAMES:
            row[name] = _parse(raw[name], _BY_NAME[name], f"{path}: row {r}, column {name!r}")
        if row["pair_kind"] not in PAIR_KINDS:
            raise ManifestError(f"{path}: row {r}, column 'pair_kind': expected one of "
                                f"{', '.join(PAIR_KINDS)}, got {row['pair_kind']!r}")
        sid = row["stimulus_id"]
        if sid in seen:
            raise ManifestError(f"{path}: row {r}: stimulus_id {sid!r} already on row {seen[sid]}")
        seen[sid] = r
        rows.append(row)
    return rows


def image_path(manifest_path, relative: str) -> Path:
    """The absolute path of an image named in the manifest at ``manifest_path``."""
    return Path(manifest_path).resolve().parent / relative

