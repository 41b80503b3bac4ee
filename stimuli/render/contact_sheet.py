"""A contact sheet of all stimuli: one row per (scene, material), full data then each ε."""
from __future__ import annotations

from pathlib import Path


from stimuli.files import atomic_path


def contact_sheet(rows: list[dict], root: Path, path: Path, thumb: int = 96) -> Path | None:
    """Write a PNG grid of the manifest ``rows`` (paths relative to ``root``).

    Rows of the grid: (object, illumination, material) in manifest order;
    columns: the full-data image, then the reduced ones by ascending ε, each
    labelled.  Returns None (and writes nothing) for an empty manifest.
    """
    from PIL import Image, ImageDraw

    if not rows:
        return None
    lines: dict = {}
    for r in rows:
        lines.setdefault((r["object"], r["illumination"], r["material"]), []).append(r)
    ncol = 1 + max(len(v) for v in lines.values())
    label_w, pad, head = 170, 2, 14
    sheet = Image.new("RGB", (label_w + ncol * (thumb + pad), head + len(lines) * (thumb + pad)), (40, 40, 40))
    draw = ImageDraw.Draw(sheet)
    draw.text((label_w, 1), "full data", fill=(230, 230, 230))
    for j, (key, items) in enumerate(lines.items()):
        y = head + j * (thumb + pad)
        draw.text((4, y + thumb // 2 - 12), f"{key[0]} / {key[1]}\n{key[2]}", fill=(230, 230, 230))
        items = sorted(items, key=lambda r: r["eps"])
        images = [items[0]["reference_png"]] + [r["test_png"] for r in items]
        for c, rel in enumerate(images):
            with Image.open(Path(root) / rel) as im:
                t = im.convert("RGB").resize((thumb, thumb), Image.Resampling.LANCZOS)
            x = label_w + c * (thumb + pad)
            sheet.paste(t, (x, y))
            if j == 0 and c > 0:
                draw.text((x, 1), f"eps {items[c - 1]['eps']:g}", fill=(230, 230, 230))
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="PNG")
    return Path(path)
