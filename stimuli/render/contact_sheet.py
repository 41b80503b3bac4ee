"""A contact sheet of all stimuli: one row per (scene, material), full data then each ε.

Under each reduced image its realised difference (the manifest's ``lstar_error``, the
BTF's mean L* error, and ``delta_e``, the displayed pair's mean ΔE over the object), red
where it is smaller than at the next smaller ε: the strength of a stimulus is visible per
ε before anyone is tested.  A build rebuilds the sheet only when :func:`sheet_key`
of its rows changed (:func:`stimuli.files.keyed_output`), and then draws again only the
rows of the grid whose images or values changed (each kept in the cache by
:func:`line_key`).
"""
from __future__ import annotations

from pathlib import Path

from stimuli.files import atomic_path, inputs_key, source_hash

#: What of a manifest row the sheet shows (its images by their hashes, and the labels).
SHEET_COLUMNS = ("object", "illumination", "material", "eps", "reference_png", "test_png",
                 "reference_sha256", "test_sha256", "lstar_error", "delta_e")

#: Text colours: normal, and a value that falls as ε rises.
TEXT, FALLS = (230, 230, 230), (255, 80, 80)


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.2f}"


#: Layout: label column, gap, header band and the two text lines under each thumbnail (px).
LABEL_W, PAD, HEAD, TEXT_H = 170, 2, 14, 24


def sheet_key(rows: list[dict], thumb: int = 96) -> str:
    """The key of the sheet of ``rows``: what it shows of them (:data:`SHEET_COLUMNS`, the
    images by their SHA-256), the thumbnail size and this module's source.  Equal keys
    give the same sheet, so a build skips it (:func:`stimuli.files.keyed_output`)."""
    return inputs_key("contact_sheet", thumb, source_hash(__name__),
                      [[r.get(c) for c in SHEET_COLUMNS] for r in rows])


def sheet_lines(rows: list[dict]) -> dict:
    """The rows of the grid: ``{(object, illumination, material): manifest rows by ascending ε}``."""
    lines: dict = {}
    for r in rows:
        lines.setdefault((r["object"], r["illumination"], r["material"]), []).append(r)
    return {k: sorted(v, key=lambda r: r["eps"]) for k, v in lines.items()}


def line_key(line, items: list[dict], thumb: int) -> str:
    """The key of one row of the grid (what :func:`draw_line` draws of it)."""
    return inputs_key("contact_sheet_line", thumb, source_hash(__name__), list(line),
                      [[r.get(c) for c in SHEET_COLUMNS] for r in items])


def draw_line(line, items: list[dict], root: Path, thumb: int):
    """One row of the grid as a PIL image: the label, the full-data image, then each ε
    with its ``L*`` and ``dE`` under it (red where the value falls from the ε before)."""
    from PIL import Image, ImageDraw

    images = [items[0]["reference_png"]] + [r["test_png"] for r in items]
    strip = Image.new("RGB", (LABEL_W + len(images) * (thumb + PAD), thumb + TEXT_H + PAD), (40, 40, 40))
    draw = ImageDraw.Draw(strip)
    draw.text((4, thumb // 2 - 12), f"{line[0]} / {line[1]}\n{line[2]}", fill=TEXT)
    for c, rel in enumerate(images):
        with Image.open(Path(root) / rel) as im:
            t = im.convert("RGB").resize((thumb, thumb), Image.Resampling.LANCZOS)
        x = LABEL_W + c * (thumb + PAD)
        strip.paste(t, (x, 0))
        if c == 0:
            continue
        r, before = items[c - 1], (items[c - 2] if c > 1 else None)
        for k, (col, name) in enumerate((("lstar_error", "L*"), ("delta_e", "dE"))):
            v = r.get(col)
            falls = (before is not None and v is not None and before.get(col) is not None
                     and v < before[col])
            draw.text((x + 2, thumb + 1 + 11 * k), f"{name} {_fmt(v)}", fill=FALLS if falls else TEXT)
    return strip


def contact_sheet(rows: list[dict], root: Path, path: Path, thumb: int = 96, cache_dir=None) -> Path | None:
    """Write a PNG grid of the manifest ``rows`` (paths relative to ``root``).

    Rows of the grid: (object, illumination, material) in manifest order;
    columns: the full-data image, then the reduced ones by ascending ε, each
    labelled with ε above the first row and with ``L*`` (BTF mean L* error) and
    ``dE`` (displayed mean ΔE) under every image, red where the value falls from
    the ε before.  With ``cache_dir``, each row is kept as
    ``CACHE_DIR/contact_sheet/KEY.png`` (:func:`line_key`), so only the rows whose
    images or values changed are decoded and drawn again.  Returns None (and writes
    nothing) for an empty manifest.
    """
    from PIL import Image, ImageDraw

    if not rows:
        return None
    lines = sheet_lines(rows)
    ncol = 1 + max(len(v) for v in lines.values())
    step = thumb + TEXT_H + PAD
    sheet = Image.new("RGB", (LABEL_W + ncol * (thumb + PAD), HEAD + len(lines) * step), (40, 40, 40))
    draw = ImageDraw.Draw(sheet)
    draw.text((LABEL_W, 1), "full data", fill=TEXT)
    for c, r in enumerate(next(iter(lines.values()))):
        draw.text((LABEL_W + (c + 1) * (thumb + PAD), 1), f"eps {r['eps']:g}", fill=TEXT)
    for j, (line, items) in enumerate(lines.items()):
        kept = Path(cache_dir) / "contact_sheet" / f"{line_key(line, items, thumb)}.png" if cache_dir else None
        strip = None
        if kept is not None and kept.is_file():
            try:
                with Image.open(kept) as im:
                    strip = im.convert("RGB")
            except OSError:                     # a damaged cache entry is drawn again
                strip = None
        if strip is None:
            strip = draw_line(line, items, root, thumb)
            if kept is not None:
                kept.parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(kept) as tmp:
                    strip.save(tmp, format="PNG")
        sheet.paste(strip, (0, HEAD + j * step))
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="PNG")
    return Path(path)
