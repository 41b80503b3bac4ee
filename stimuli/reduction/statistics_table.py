"""Table 1 of the paper, as a console table and a CSV file."""
from __future__ import annotations

import csv
import io
from pathlib import Path

from stimuli.files import atomic_write_text, inputs_key, source_hash
from stimuli.reduction.statistics import FIELDS, BTFStatistics
from stimuli.reduction.figures import new_figure, save_figure

_HEAD = {"var_L": "L", "var_a": "a", "var_b": "b",
         "sigma1": "sigma1", "sigma2": "sigma2", "sigma3": "sigma3"}


def format_table(rows: dict[str, BTFStatistics]) -> str:
    """A Table-1-like text table: variances (L*²) and, in brackets, standard deviations."""
    name_w = max([len("material")] + [len(n) for n in rows])
    cells = [f"{_HEAD[f]:>16}" for f in FIELDS]
    lines = [f"{'material':<{name_w}}" + "".join(cells),
             f"{'':<{name_w}}" + "".join(f"{'var (sd)':>16}" for _ in FIELDS)]
    for name, st in rows.items():
        sd = st.sd()
        lines.append(f"{name:<{name_w}}" + "".join(
            f"{getattr(st, f):>9.1f} ({sd[f]:4.1f})" for f in FIELDS))
    return "\n".join(lines)


def write_csv(rows: dict[str, BTFStatistics], path, extra: dict[str, dict] | None = None) -> Path:
    """One row per material: the variances, their standard deviations (``sd_*``) and ``extra``."""
    buf = io.StringIO()
    first = next(iter(rows.values())).as_row()
    extra = extra or {}
    extra_cols = list(dict.fromkeys(k for e in extra.values() for k in e))
    w = csv.DictWriter(buf, fieldnames=["material"] + list(first) + extra_cols)
    w.writeheader()
    for name, st in rows.items():
        w.writerow({"material": name, **st.as_row(), **extra.get(name, {})})
    return atomic_write_text(path, buf.getvalue())


def table_key(rows: dict[str, BTFStatistics], extra: dict[str, dict] | None = None) -> str:
    """The key of ``statistics.csv`` and ``statistics.png`` of ``rows``: the numbers, the
    extra columns and the code that writes and draws them (:func:`stimuli.files.keyed_output`)."""
    return inputs_key("statistics", [(n, st.as_row()) for n, st in rows.items()], extra or {},
                      source_hash(__name__, "stimuli.reduction.figures"))


def plot_statistics(rows: dict[str, BTFStatistics], path) -> Path:
    """Bar chart of sd σ1, σ2, σ3 per material (L*), the paper's Table 1 at a glance."""
    import numpy as np


    names = list(rows)
    fig = new_figure((max(5.0, 0.9 * len(names) + 2), 3.6))
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(names))
    for j, f in enumerate(("sigma1", "sigma2", "sigma3")):
        ax.bar(x + (j - 1) * 0.27, [rows[n].sd()[f] for n in names], 0.27,
               label=f"sd σ{j + 1}")
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.set_ylabel("standard deviation [L*]")
    ax.set_title("BTF variance metrics (Table 1)")
    ax.legend(frameon=False, fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)
