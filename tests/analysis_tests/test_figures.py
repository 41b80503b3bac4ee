"""The report's figures: the threshold axis rule, row titles clear of the row above, interval bars apart."""
import math

import pytest

from analysis import figures as F
from analysis.pipeline import analyze
from analysis.config import AnalysisConfig
from fixtures.analysis import make_study


@pytest.fixture
def figs(monkeypatch):
    """Every figure drawn, kept open instead of turned into PNG bytes."""
    drawn = []
    monkeypatch.setattr(F, "figure_png", lambda fig, crop=None: drawn.append(fig) or b"")
    yield drawn
    import matplotlib.pyplot as plt
    for f in drawn:
        plt.close(f)


def _row(m, ill, e, lo, hi, es, sd=3.0):
    return {"material": m, "illumination": ill, "eps_hat_input": e, "ci95_lo": lo, "ci95_hi": hi,
            "eps_sigma": es, "conservative": es <= e, "sigma3_sd": sd, "kA": 100.0}


def test_figure9_axis_ends_above_the_tested_range_and_marks_what_lies_beyond(figs):
    """One bootstrap bound of 1000 (or an extrapolated ε̂ of 358) must not set the axis."""
    rows = [_row("alu", "grace", 9.0, 6.0, 1000.0, 8.0), _row("wool", "grace", 358.0, 12.0, math.inf, 5.0),
            _row("alu", "average", 7.0, 5.0, 9.0, 6.0), _row("wool", "average", 4.0, 3.0, 5.0, 30.0)]
    F.fig_scaling(rows, {"grace": 1.0, "average": 1.0}, "t", eps_max=18.0)
    (fig,) = figs
    ax0, ax1 = fig.axes[:2]
    assert ax0.get_ylim() == pytest.approx((0.0, F.AXIS_HEADROOM * 18.0))
    marks = [t.get_text() for a in (ax0, ax1) for t in a.texts if t.get_text().startswith("↑")]
    assert sorted(marks) == ["↑1e+03", "↑30", "↑358"]                   # each value beyond the axis, printed
    heights = [p.get_height() for p in ax0.patches]
    assert max(heights) <= F.AXIS_HEADROOM * 18.0 + 1e-9                # no bar runs past the edge
    assert 9.0 in heights                                              # bars inside the range as they are


def test_axis_rule():
    assert F.axis_top(18.0) == pytest.approx(22.5)
    assert F.axis_top(0.0) == F.axis_top(float("nan")) == 1.0


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("figs")
    m, files = make_study(root, observers=3, spread=0.1)
    res = analyze(files, root / "out", AnalysisConfig(n_boot=30, workers=1), figures=False)
    return res


def test_curve_grid_titles_are_clear_of_the_row_above(figs, study):
    recs = study.records
    obj = next(r.group.object for r in recs if r.group.level == "condition")
    import dataclasses
    # eight materials: two rows of four panels
    extra = []
    for k in range(8):
        for r in recs:
            if r.group.level == "condition" and r.group.object == obj:
                extra.append(dataclasses.replace(r, group=dataclasses.replace(r.group, material=f"m{k}")))
    F.fig_conditions(extra, obj)
    (fig,) = figs
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    panels = [a for a in fig.axes if a.get_visible() and a.axison]
    rows = sorted({round(a.get_position().y0, 3) for a in panels}, reverse=True)
    assert len(rows) == 2
    upper = [a for a in panels if round(a.get_position().y0, 3) == rows[0]]
    lower = [a for a in panels if round(a.get_position().y0, 3) == rows[1]]
    lowest_tick = min(t.get_window_extent(renderer).y0 for a in upper for t in a.get_xticklabels() if t.get_text())
    highest_title = max(a.title.get_window_extent(renderer).y1 for a in lower)
    assert highest_title < lowest_tick


def test_interval_bars_of_one_panel_are_drawn_on_separate_rows(figs, study):
    recs = study.records
    cond = [r for r in recs if r.group.level == "condition"]
    obj = max({r.group.object for r in cond}, key=lambda o: len({r.group.illumination for r in cond
                                                                  if r.group.object == o}))
    F.fig_conditions(recs, obj)
    (fig,) = figs
    ax = fig.axes[0]
    bars = [ln for ln in ax.lines if ln.get_linewidth() == 3 and len(ln.get_ydata()) == 2]
    ys = sorted({float(ln.get_ydata()[0]) for ln in bars})
    assert len(bars) >= 2 and len(ys) == len(bars)                     # no two bars on one row
    assert all(abs(y - 0.25) <= 0.1 for y in ys)                       # all around the ψ = 0.25 line


def test_a_cropped_figure_keeps_everything_it_draws_and_a_white_margin():
    """figure_png crops by pixels: the legend beside the axes and the rotated labels below are kept (the
    canvas got room for them), with CROP_PAD_IN of white on every side; crop=False keeps the canvas."""
    import io

    import numpy as np
    from PIL import Image
    plt = F._plt()

    def drawing():
        fig, ax = plt.subplots(figsize=(4, 3))
        ax.bar(range(3), [1, 2, 3], label="a long legend entry")
        ax.set_xticks(range(3))
        ax.set_xticklabels(["first label", "second label", "a much longer third label"], rotation=40, ha="right")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
        F.add_room(fig, right=2.0, bottom=1.5)
        return fig

    png = np.asarray(Image.open(io.BytesIO(F.figure_png(drawing()))).convert("RGB"))
    ink = np.any(png != 255, axis=2)
    pad = round(F.CROP_PAD_IN * F.DPI)
    rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    assert (rows[0], cols[0]) == (pad, pad) and (len(ink) - 1 - rows[-1], ink.shape[1] - 1 - cols[-1]) == (pad, pad)
    full = Image.open(io.BytesIO(F.figure_png(drawing(), crop=False)))
    assert full.size == (round(6 * F.DPI), round(4.5 * F.DPI))
    assert png.shape[0] < full.size[1] and png.shape[1] < full.size[0]
