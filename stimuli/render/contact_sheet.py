"""A contact sheet of all stimuli: one row per (scene, material), full data then each ε.

Under each reduced image its realised difference (the manifest's ``lstar_error``, the
BTF's mean L* error, and ``delta_e``, the displayed pair's mean ΔE over the object), red
where it is smaller than at the next smaller ε: the strength of a stimulus is visible per
ε before anyone is tested.  A build rebuilds the sheet only when :func:`sheet_key`
of its rows changed (:func:`stimuli.files.keyed_output`).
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


def sheet_key(rows: list[dict], thumb: int = 96) -> str:
    """The key of the sheet of ``rows``: what it shows of them (:data:`SHEET_COLUMNS`, the
    images by their SHA-256), the thumbnail size and this module's source.  Equal keys
    give the same sheet, so a build skips it (:func:`stimuli.files.keyed_output`)."""
    return inputs_key("contact_sheet", thumb, source_hash(__name__),
                      [[r.get(c) for c in SHEET_COLUMNS] for r in rows])


def contact_sheet(rows: list[dict], root: Path, path: Path, thumb: int = 96) -> Path | None:
    """Write a PNG grid of the manifest ``rows`` (paths relative to ``root``).

    Rows of the grid: (object, illumination, material) in manifest order;
    columns: the full-data image, then the reduced ones by ascending ε, each
    labelled with ε above the first row and with ``L*`` (BTF mean L* error) and
    ``dE`` (displayed mean ΔE) under every image, red where the value falls from
    the ε before.  Returns None (and writes nothing) for an empty manifest.
    """
    from PIL import Image, ImageDraw

    if not rows:
        return None
    lines: dict = {}
    for r in rows:
        lines.setdefault((r["object"], r["illumination"], r["material"]), []).append(r)
    ncol = 1 + max(len(v) for v in lines.values())
    label_w, pad, head, text_h = 170, 2, 14, 24
    step = thumb + text_h + pad
    sheet = Image.new("RGB", (label_w + ncol * (thumb + pad), head + len(lines) * step), (40, 40, 40))
    draw = ImageDraw.Draw(sheet)
    draw.text((label_w, 1), "full data", fill=TEXT)
    for j, (key, items) in enumerate(lines.items()):
        y = head + j * step
        draw.text((4, y + thumb // 2 - 12), f"{key[0]} / {key[1]}\n{key[2]}", fill=TEXT)
        items = sorted(items, key=lambda r: r["eps"])
        images = [items[0]["reference_png"]] + [r["test_png"] for r in items]
        for c, rel in enumerate(images):
            with Image.open(Path(root) / rel) as im:
                t = im.convert("RGB").resize((thumb, thumb), Image.Resampling.LANCZOS)
            x = label_w + c * (thumb + pad)
            sheet.paste(t, (x, y))
            if j == 0 and c > 0:
                draw.text((x, 1), f"eps {items[c - 1]['eps']:g}", fill=TEXT)
            if c == 0:
                continue
            r, before = items[c - 1], (items[c - 2] if c > 1 else None)
            for k, (col, name) in enumerate((("lstar_error", "L*"), ("delta_e", "dE"))):
                v = r.get(col)
                falls = (before is not None and v is not None and before.get(col) is not None
                         and v < before[col])
                draw.text((x + 2, y + thumb + 1 + 11 * k), f"{name} {_fmt(v)}", fill=FALLS if falls else TEXT)
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="PNG")
    return Path(path)
