"""The figures of ``analyze`` as PNG bytes (matplotlib, Agg backend: no display needed).

* :func:`fig_conditions` — psychometric curves with data points and 95 % CI
  bars at ψ = 0.25 per material, one curve per illumination, the pooled fit in
  black (Figure 8);
* :func:`fig_pooled` — the fits pooled over materials per scene, with 68 %
  intervals at ψ = 0.25, 0.5, 0.75 (Figure 7);
* :func:`fig_thresholds` — ε̂ at 0.25 per material and scene with 95 % bars;
* :func:`fig_scaling` — measured ε̂ beside εσ = s·σ3 per illumination and on
  average, with kA and σ3 (Figures 9 and 11);
* :func:`fig_compression` — mean response ± 2 SE per material and
  illumination against the 25 % criterion (Figure 13);
* :func:`fig_observers` — per-observer ε̂ at 0.25 per scene.

Bar charts of thresholds share one axis rule (:func:`axis_top`): the y-axis ends a
little above the largest tested ε, and a bar, interval or εσ beyond it is drawn up
to the edge and marked with an arrow and its value (:func:`draw_clipped`).  One
extrapolated bootstrap bound of ε = 1000 would otherwise set the axis and flatten
every bar.

matplotlib is imported inside each function, so ``import analysis`` stays light.  Every figure is
drawn once (:func:`figure_png`): the curve grids on fixed margins, the others on a canvas with room
for what they draw, cropped by their pixels.
"""
from __future__ import annotations

import io
import math

import numpy as np

from experiment.psychometric import psi

#: The y-axis of a threshold bar chart ends at this multiple of the largest tested ε.
AXIS_HEADROOM = 1.25

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def load() -> None:
    """Import matplotlib (Agg) now, ahead of the first figure (about half a second)."""
    _plt()


#: Resolution of every figure's PNG, and the white kept around a cropped figure's content.
DPI = 90
CROP_PAD_IN = 0.1


def figure_png(fig, crop: bool | None = None) -> bytes:
    """PNG bytes of a finished figure, which is then closed (every ``fig_*`` ends here).

    ``crop``: cut the figure to what it draws, plus :data:`CROP_PAD_IN` of white.  The figure is
    drawn once and cropped by its pixels (what ``bbox_inches="tight"`` gives, without its second
    pass over every artist), so a figure that crops must have room on its canvas for everything
    it draws (:func:`add_room`).  By default only a figure without a layout engine is cropped: one
    with ``layout="constrained"`` already fits its content into its size, and a figure laid out on
    fixed margins says ``crop=False``."""
    from PIL import Image
    if crop is None:
        crop = fig.get_layout_engine() is None
    fig.set_dpi(DPI)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[:, :, :3]   # the background is opaque white: no alpha to keep
    if crop:
        ink = np.any(rgb != 255, axis=2)
        rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
        if len(rows):
            pad = round(CROP_PAD_IN * DPI)
            rgb = rgb[max(rows[0] - pad, 0):rows[-1] + pad + 1, max(cols[0] - pad, 0):cols[-1] + pad + 1]
    buf = io.BytesIO()
    # zlib level 1: a third of the default level's time for files 5 % larger
    Image.fromarray(np.ascontiguousarray(rgb)).save(buf, format="png", dpi=(DPI, DPI), compress_level=1)
    _plt().close(fig)
    return buf.getvalue()


def add_room(fig, left: float = 0.0, right: float = 0.0, bottom: float = 0.0, top: float = 0.0) -> None:
    """Widen the canvas around the axes by so many inches on each side (the axes keep their size), for
    what a cropped figure draws beyond its default margins: rotated tick labels, a legend outside."""
    w, h = fig.get_size_inches()
    p = fig.subplotpars
    nw, nh = w + left + right, h + bottom + top
    fig.set_size_inches(nw, nh)
    fig.subplots_adjust(left=(p.left * w + left) / nw, right=1 - ((1 - p.right) * w + right) / nw,
                        bottom=(p.bottom * h + bottom) / nh, top=1 - ((1 - p.top) * h + top) / nh)


def axis_top(eps_max: float) -> float:
    """Upper end of a threshold bar chart's y-axis: :data:`AXIS_HEADROOM` × the largest tested ε."""
    return AXIS_HEADROOM * float(eps_max) if eps_max and math.isfinite(eps_max) and eps_max > 0 else 1.0


def tested_max(records) -> float:
    """The largest ε tested in any of the ``records``' groups (NaN when none has data)."""
    xm = [float(r.group.x.max()) for r in records if len(r.group.x)]
    return max(xm) if xm else math.nan


def draw_clipped(ax, x: float, value: float, top: float, colour="black") -> bool:
    """Mark a value that lies above the axis at ``top``: an arrow at the edge and the value.

    Returns True when ``value`` was beyond the axis (and so marked)."""
    if not (math.isfinite(value) or value == math.inf) or value <= top:
        return False
    text = "∞" if value == math.inf else f"{value:.3g}"
    # upright along the bar, hanging from the edge: neighbouring bars' marks do not collide
    ax.annotate(f"↑{text}", (x, top), xytext=(0, -2), textcoords="offset points", ha="center", va="top",
                fontsize=6, color=colour, clip_on=False, rotation=90)
    return True


def _curve(ax, rec, x_max, colour, label, lw=1.5, ls="-", ci_levels=(0.25,), coverage="ci95", points=True,
           bar_offset=0.0):
    """One fit: data points (area ∝ trials), the curve, and its threshold intervals drawn at
    ψ + ``bar_offset`` (curves of one panel get different offsets so their bars do not overlap)."""
    g = rec.group
    if points and len(g.x):
        ax.scatter(*_points(rec), color=colour, alpha=0.6, edgecolor="none")
    if rec.ok:
        xs = np.linspace(0.0, x_max, 300)
        ax.plot(xs, psi(xs, rec.alpha, rec.beta, rec.gamma, rec.lam, rec.family), color=colour, lw=lw, ls=ls,
                label=label)
        for pl in ci_levels:
            t = rec.threshold(pl)
            lo, hi = t[coverage]
            if t["status"] in ("ok", "extrapolated", "below") and math.isfinite(t["value"]):
                y = pl + bar_offset
                if math.isfinite(lo):
                    ax.plot([lo, min(hi, x_max) if math.isfinite(hi) else x_max], [y, y], color=colour, lw=3,
                            alpha=0.45, solid_capstyle="butt")
                    if not hi <= x_max:                       # the interval runs on past the panel
                        ax.plot([x_max], [y], marker=">", color=colour, ms=4, clip_on=False)
                ax.plot([t["value"]], [y], marker="|", color=colour, ms=10)
    else:
        ax.plot([], [], color=colour, ls=":", label=f"{label} (no fit)")


def _points(rec):
    """A fit's data points for a scatter: ε, the proportion of "yes" and the marker area (∝ trials)."""
    g = rec.group
    return g.x, g.k / np.maximum(g.n, 1), 12 + 60 * g.n / max(g.n.max(), 1)


def _margins(width, height, nrow, ncol, left, right, bottom, top, wgap, hgap) -> dict:
    """``gridspec_kw`` of a grid of panels with fixed margins and gaps in inches."""
    aw = (width - left - right - wgap * (ncol - 1)) / ncol
    ah = (height - bottom - top - hgap * (nrow - 1)) / nrow
    return {"left": left / width, "right": 1 - right / width, "bottom": bottom / height, "top": 1 - top / height,
            "wspace": wgap / aw, "hspace": hgap / ah}


def _x_max(recs):
    t = tested_max(recs)
    return 1.1 * t if math.isfinite(t) else 1.0


def fig_conditions(records, obj: str, pooled: dict | None = None, title: str = "") -> bytes:
    """One panel per material: data, fit and 95 % bar at ψ = 0.25 per illumination (Figure 8)."""
    plt = _plt()
    cond = [r for r in records if r.group.level == "condition" and r.group.object == obj]
    mats = sorted({r.group.material for r in cond})
    illums = sorted({r.group.illumination for r in cond})
    ncol = min(4, len(mats)) or 1
    nrow = math.ceil(len(mats) / ncol) or 1
    # fixed margins in inches (a layout engine would measure every label of every panel at each save):
    # room for the tick labels and axis labels, each row's title clear of the tick labels of the row above
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.8 * nrow), squeeze=False, sharey=True,
                             gridspec_kw=_margins(3.2 * ncol, 2.8 * nrow, nrow, ncol, left=0.55, right=0.1,
                                                  bottom=0.45, top=0.55, wgap=0.12, hgap=0.5))
    x_max = _x_max(cond)
    n_bars = len(illums) + bool(pooled)
    offsets = [0.05 * (j - (n_bars - 1) / 2) for j in range(n_bars)]     # one ψ row per curve's 95 % bar
    for ax, m in zip(axes.flat, mats):
        dots = []                  # (ε, P(yes), area, colour): one scatter per panel, not one per curve
        for j, ill in enumerate(illums):
            for r in cond:
                if r.group.material == m and r.group.illumination == ill:
                    _curve(ax, r, x_max, _COLOURS[j % len(_COLOURS)], ill, bar_offset=offsets[j], points=False)
                    if len(r.group.x):
                        dots.append((*_points(r), [_COLOURS[j % len(_COLOURS)]] * len(r.group.x)))
        if dots:                   # drawn under every line, as one scatter per curve was (zorder 1 < 2)
            x, y, area, colours = zip(*dots)
            ax.scatter(np.concatenate(x), np.concatenate(y), s=np.concatenate(area), color=sum(colours, []),
                       alpha=0.6, edgecolor="none")
        if pooled and m in pooled:
            _curve(ax, pooled[m], x_max, "black", "all (pooled)", lw=2.0, points=False, bar_offset=offsets[-1])
        ax.axhline(0.25, color="grey", lw=0.6, ls="--")
        ax.set_title(m, fontsize=9, y=1.0)      # placed, not moved clear of top tick labels (there are none)
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlim(0, x_max)
    for ax in axes.flat[len(mats):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("ε")
    for ax in axes[:, 0]:
        ax.set_ylabel("P(yes)")
    axes.flat[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title or f"{obj}: psychometric functions per material (bars: 95 % CI of ε̂ at ψ = 0.25, "
                          f"one row per curve around the dashed line)", fontsize=10)
    return figure_png(fig, crop=False)


def fig_pooled(records, scaling_object: str = "sphere") -> bytes:
    """Fits pooled over materials: per illumination on the scaling object, per object under the
    illumination that most objects share (Figure 7); bars: 68 % CIs at 0.25, 0.5, 0.75."""
    plt = _plt()
    scenes = [r for r in records if r.group.level == "scene"]
    panels = []
    on_obj = [r for r in scenes if r.group.object == scaling_object]
    if on_obj:
        panels.append((f"{scaling_object}: illuminations", on_obj, lambda r: r.group.illumination))
    counts = {}
    for r in scenes:
        counts.setdefault(r.group.illumination, set()).add(r.group.object)
    if counts:
        ill = max(sorted(counts), key=lambda i: len(counts[i]))
        if len(counts[ill]) > 1:
            panels.append((f"{ill}: objects", [r for r in scenes if r.group.illumination == ill],
                           lambda r: r.group.object))
    if not panels:
        panels.append(("scenes", scenes, lambda r: f"{r.group.object}/{r.group.illumination}"))
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.8), squeeze=False, sharey=True)
    x_max = _x_max(scenes)
    for ax, (title, recs, lab) in zip(axes[0], panels):
        n = len(recs)
        for j, r in enumerate(sorted(recs, key=lab)):
            _curve(ax, r, x_max, _COLOURS[j % len(_COLOURS)], lab(r), ci_levels=(0.25, 0.5, 0.75), coverage="ci68",
                   bar_offset=0.03 * (j - (n - 1) / 2))
        ax.set_title(title, fontsize=10, y=1.0)
        ax.set_xlabel("ε")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlim(0, x_max)
        ax.legend(fontsize=8, loc="lower right")
    axes[0, 0].set_ylabel("P(yes), all materials")
    fig.suptitle("Psychometric functions pooled over materials (bars: 68 % CIs)", fontsize=10)
    add_room(fig, left=0.2, bottom=0.4, top=0.2)
    return figure_png(fig)


def _bar_value(t):
    """Height and marker of a threshold in bar charts: below → 0, above/undefined → none."""
    st = t["status"]
    if st == "below":
        return 0.0, "below"
    if st in ("ok", "extrapolated") and math.isfinite(t["value"]):
        return t["value"], st
    return float("nan"), st


def fig_thresholds(records, scenes) -> bytes:
    """ε̂ at 0.25 per material (groups) and scene (bars), 95 % bootstrap bars."""
    plt = _plt()
    cond = {(r.group.material, r.group.object, r.group.illumination): r for r in records if r.group.level == "condition"}
    mats = sorted({m for m, _, _ in cond})
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(mats) * max(1, len(scenes)) / 3), 3.8))
    w = 0.8 / max(len(scenes), 1)
    top = axis_top(tested_max(cond.values()))
    for j, (o, i) in enumerate(scenes):
        xs, hs, lo, hi, marks = [], [], [], [], []
        for a, m in enumerate(mats):
            r = cond.get((m, o, i))
            if r is None:
                continue
            t = r.threshold(0.25)
            h, st = _bar_value(t)
            xs.append(a + (j - (len(scenes) - 1) / 2) * w)
            hs.append(min(h, top) if math.isfinite(h) else h)
            l_, u_ = t["ci95"]
            lo.append(min(h, top) - l_ if math.isfinite(l_) and math.isfinite(h) else 0.0)
            hi.append((min(u_, top) - min(h, top)) if math.isfinite(h) and not math.isnan(u_) else 0.0)
            if math.isfinite(h):
                draw_clipped(ax, xs[-1], h if h > top else u_, top)
            marks.append(st)
        hs_arr = np.nan_to_num(np.array(hs, float))
        bars = ax.bar(xs, hs_arr, w, color=_COLOURS[j % len(_COLOURS)], label=f"{o}/{i}",
                      yerr=[np.maximum(lo, 0), np.maximum(hi, 0)], capsize=2, error_kw={"lw": 0.8})
        for b, st in zip(bars, marks):
            if st == "extrapolated":
                b.set_hatch("//")
            if st in ("below", "above", "undefined"):
                ax.text(b.get_x() + b.get_width() / 2, 0.2, {"below": "b", "above": "a", "undefined": "–"}[st],
                        ha="center", fontsize=7)
    ax.set_xticks(range(len(mats)))
    ax.set_xticklabels(mats, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("ε̂ (ψ = 0.25)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))     # beside the bars, never over them
    ax.set_ylim(0, top)
    ax.set_title("Thresholds per condition (hatched: extrapolated; b: below the tested range; a: above; "
                 "↑: beyond the axis, value printed)", fontsize=9, y=1.0)
    add_room(fig, left=0.3, right=2.5, bottom=1.5, top=0.3)        # the legend beside, the rotated names
    return figure_png(fig)


def fig_scaling(rows, s: dict, title: str, eps_max: float | None = None) -> bytes:
    """Measured ε̂ (95 % bars) beside εσ per material, per illumination and on average (Figures 9, 11).

    ``eps_max``: the largest tested ε; the y-axis ends at :func:`axis_top` of it and what
    lies beyond (an extrapolated ε̂, a bootstrap bound) is marked at the edge.  None: the
    axis fits the finite ε̂ and εσ (a caller without the tested range).
    """
    plt = _plt()
    if eps_max is None:
        vals = [v for r in rows for v in (r["eps_hat_input"], r["eps_sigma"]) if math.isfinite(v)]
        eps_max = max(vals, default=1.0) / AXIS_HEADROOM * 1.1
    top = axis_top(eps_max)
    illums = [i for i in dict.fromkeys(r["illumination"] for r in rows) if i != "average"] + ["average"]
    mats = list(dict.fromkeys(r["material"] for r in rows))
    by = {(r["material"], r["illumination"]): r for r in rows}
    fig, axes = plt.subplots(1, len(illums), figsize=(max(3.0, 0.55 * len(mats)) * len(illums), 3.6),
                             squeeze=False, sharey=True)
    for ax, ill in zip(axes[0], illums):
        # one bar call per series and panel (a call per bar cost a third of analyze's figure time)
        pos, h_meas, err_lo, err_hi, pos_s, h_sig = [], [], [], [], [], []
        for a, m in enumerate(mats):
            r = by.get((m, ill))
            if r is None:
                continue
            e = r["eps_hat_input"]
            h = min(e, top) if math.isfinite(e) else 0.0
            lo_e = hi_e = math.nan                      # no interval: no error bar at all (NaN draws nothing)
            if math.isfinite(r["ci95_lo"]) and math.isfinite(e):
                lo_e, hi_e = max(h - r["ci95_lo"], 0), max(min(r["ci95_hi"], top) - h, 0)
            pos.append(a - 0.2)
            h_meas.append(h)
            err_lo.append(lo_e)
            err_hi.append(hi_e)
            draw_clipped(ax, a - 0.2, e if math.isfinite(e) and e > top else r["ci95_hi"], top)
            es = r["eps_sigma"]
            pos_s.append(a + 0.2)
            h_sig.append(min(es, top) if math.isfinite(es) else 0.0)
            draw_clipped(ax, a + 0.2, es, top)
            if r["conservative"] is False:
                ax.text(a + 0.2, (min(es, top) if math.isfinite(es) else 0) + 0.2, "!", ha="center", color="red",
                        fontsize=9)
        if pos:
            ax.bar(pos, h_meas, 0.4, color="#1f77b4" if ill != "average" else "#444444",
                   yerr=[err_lo, err_hi] if any(math.isfinite(v) for v in err_lo) else None, capsize=2,
                   error_kw={"lw": 0.8}, label="ε̂ measured")
            ax.bar(pos_s, h_sig, 0.4, color="#ffbf00" if ill == "average" else "#ff7f0e", label="εσ = s·σ3")
        labels = list(mats)
        if ill == "average":          # Figure 9's bottom rows: sd σ3 and kA at the average εσ
            for a, m in enumerate(mats):
                r = by.get((m, ill))
                if r is not None:
                    ka = r.get("kA")
                    labels[a] = (f"{m} (σ3 {r['sigma3_sd']:.1f}"
                                 + (f", kA {ka:.0f})" if ka is not None and math.isfinite(ka) else ")"))
        ax.set_xticks(range(len(mats)))
        ax.set_xticklabels(labels, rotation=40, ha="right", fontsize=7)
        sv = s.get(ill)
        ax.set_title(f"{ill}" + (f" (s={sv:.3g})" if sv is not None and math.isfinite(sv) else ""), fontsize=9, y=1.0)
    axes[0, 0].set_ylabel("ε")
    axes[0, 0].set_ylim(0, top)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title + "  (!: εσ above the measured ε̂, not conservative; ↑: beyond the axis, value printed)",
                 fontsize=9)
    add_room(fig, left=0.3, bottom=2.5, top=0.3)                   # the long rotated labels under "average"
    return figure_png(fig)


def fig_compression(rows, criterion: float = 0.25) -> bytes:
    """Mean response ± 2 SE per material, one panel per illumination (Figure 13)."""
    plt = _plt()
    illums = sorted({(r["object"], r["illumination"]) for r in rows})
    mats = sorted({r["material"] for r in rows})
    fig, axes = plt.subplots(1, len(illums), figsize=(max(3.0, 0.5 * len(mats)) * len(illums), 3.4),
                             squeeze=False, sharey=True)
    for ax, (o, i) in zip(axes[0], illums):
        for a, m in enumerate(mats):
            for r in rows:
                if r["material"] == m and r["object"] == o and r["illumination"] == i:
                    ax.bar(a, r["mean"], 0.6, color="#1f77b4", yerr=2 * r["se"], capsize=2)
        ax.axhline(criterion, color="red", lw=0.8, ls="--")
        ax.set_xticks(range(len(mats)))
        ax.set_xticklabels(mats, rotation=40, ha="right", fontsize=7)
        ax.set_title(f"{o}/{i}", fontsize=9, y=1.0)
        ax.set_ylim(0, 1)
    axes[0, 0].set_ylabel("mean response ± 2 SE")
    fig.suptitle(f"Compression pairs (LPCA vs LPCA+): dashed line = the {criterion:.0%} criterion", fontsize=9)
    add_room(fig, left=0.3, bottom=1.5, top=0.3)
    return figure_png(fig)


def fig_observers(records) -> bytes:
    """Each observer's ε̂ at 0.25 per scene (pooled over materials); 'below' at 0."""
    plt = _plt()
    obs = [r for r in records if r.group.level == "observer-scene"]
    scenes = sorted({(r.group.object, r.group.illumination) for r in obs})
    fig, ax = plt.subplots(figsize=(max(4, 1.3 * len(scenes)), 3.4))
    rng = np.random.default_rng(0)
    for j, sc in enumerate(scenes):
        vals = []
        for r in obs:
            if (r.group.object, r.group.illumination) == sc:
                h, st = _bar_value(r.threshold(0.25))
                if math.isfinite(h):
                    vals.append(h)
        if vals:
            ax.scatter(j + rng.uniform(-0.15, 0.15, len(vals)), vals, s=14, color=_COLOURS[j % len(_COLOURS)])
            ax.plot([j - 0.25, j + 0.25], [np.median(vals)] * 2, color="black", lw=1.5)
    ax.set_xticks(range(len(scenes)))
    ax.set_xticklabels([f"{o}/{i}" for o, i in scenes], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("observer's ε̂ (ψ = 0.25)")
    ax.set_title("Per-observer thresholds, pooled over materials (line: median)", fontsize=9, y=1.0)
    add_room(fig, left=0.3, bottom=1.5, top=0.3)
    return figure_png(fig)


__all__ = ["AXIS_HEADROOM", "DPI", "CROP_PAD_IN", "load", "add_room", "axis_top", "tested_max", "draw_clipped",
           "figure_png", "fig_conditions", "fig_pooled", "fig_thresholds", "fig_scaling", "fig_compression",
           "fig_observers"]
