"""One-off conversion of the npm package ``bunny`` 1.0.1 into ``bunny.npz``.

This script documents how the committed asset was made; nothing runs it at build
or run time (the package must work offline).  To redo the conversion::

    cd /tmp && npm pack bunny@1.0.1 && tar xzf bunny-1.0.1.tgz
    python stimuli/assets/convert_bunny.py /tmp/package/index.js stimuli/assets/bunny.npz

The package's ``index.js`` is two CommonJS assignments, ``exports.positions=[...]``
and ``exports.cells=[...]``, whose right-hand sides are plain JSON, so no
JavaScript engine is needed.  Positions are stored as float64 (the source has six
decimals, float32 would round them) and triangles as int32, unchanged: scaling,
centring and the UV parameterisation happen in :func:`stimuli.scenes.objects.bunny`, so
the asset stays a faithful copy of the source.
"""
import json
import re
import sys

import numpy as np


def parse(js_text):
    """Return ``(positions (V, 3) float64, cells (F, 3) int32)`` from the package's index.js."""
    parts = dict(re.findall(r"exports\.(\w+)\s*=\s*(\[.*?\]\])\s*;?", js_text, flags=re.S))
    pos = np.asarray(json.loads(parts["positions"]), dtype=np.float64)
    cells = np.asarray(json.loads(parts["cells"]), dtype=np.int32)
    if pos.ndim != 2 or pos.shape[1] != 3 or cells.ndim != 2 or cells.shape[1] != 3:
        raise ValueError(f"unexpected shapes {pos.shape}, {cells.shape}")
    return pos, cells


def main(src, dst):
    with open(src, encoding="utf-8") as f:
        pos, cells = parse(f.read())
    np.savez_compressed(dst, positions=pos, cells=cells,
                        source=np.array("npm bunny 1.0.1 (index.js), Stanford 3D Scanning Repository"))
    print(f"{dst}: {len(pos)} vertices, {len(cells)} triangles")


if __name__ == "__main__":
    main(*sys.argv[1:3])
