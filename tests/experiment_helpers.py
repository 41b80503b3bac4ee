"""Helpers of the experiment tests: small stimuli, configs, a virtual display and an X observer.

* :func:`make_stimuli` writes a manifest and uniform-colour sRGB PNGs (each image
  one known colour, so a screen pixel tells which image is shown where).
* :func:`write_config` writes an experiment TOML under ``root/config/``.
* :func:`xvfb` starts a private Xvfb (or reuses ``$DISPLAY`` when it works).
* :class:`XScreen` reads screen pixels and injects key presses with XTest,
  from outside the runner's process: what it sees is what an observer sees.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from PIL import Image

from stimuli.manifest import write_manifest

BG = (64, 64, 64)
SCREEN = (800, 600)          # the Xvfb screen and the test configs' display


def colour(kind: str, k: int) -> tuple[int, int, int]:
    """Distinct, non-grey colours: references red-ish, test images blue-ish."""
    if kind == "ref":
        return (200, 20 + 15 * k, 30)
    return (30, 20 + 9 * k, 210)


def make_stimuli(root, materials=("alu", "wool"), eps=(3.0, 9.0), scenes=(("sphere", "point"),),
                 size=(100, 100)) -> Path:
    """A manifest with one reference image per condition and one test image per (condition, ε)."""
    root = Path(root)
    img_dir = root / "stimuli"
    img_dir.mkdir(parents=True, exist_ok=True)
    rows, c, t = [], 0, 0
    w, h = size
    for m in materials:
        for obj, ill in scenes:
            ref = f"{obj}-{ill}-{m}-ref.png"
            Image.fromarray(np.full((h, w, 3), colour("ref", c), np.uint8)).save(img_dir / ref)
            c += 1
            for e in eps:
                test = f"{obj}-{ill}-{m}-eps{e:04.1f}.png"
                Image.fromarray(np.full((h, w, 3), colour("test", t), np.uint8)).save(img_dir / test)
                t += 1
                rows.append(dict(stimulus_id=f"{obj}-{ill}-{m}-eps{e:04.1f}", pair_kind="reduction",
                                 material=m, object=obj, illumination=ill, eps=e,
                                 reference_png=f"stimuli/{ref}", test_png=f"stimuli/{test}",
                                 width=w, height=h, k=10, n_images=81, sigma1=1.0, sigma2=1.0,
                                 sigma3=0.5, exposure=1.0, btf_hash="b", scene_hash="s",
                                 reference_sha256=_sha(img_dir / ref), test_sha256=_sha(img_dir / test)))
    return write_manifest(root / "manifest.csv", rows)


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_config(root, manifest="manifest.csv", **sections) -> Path:
    """An experiment config for tests: the Xvfb screen, full-screen, short timings.

    ``sections`` override keys, e.g. ``timing={"timeout_s": 10.0}``.
    """
    base = {
        "experiment": {"name": "test", "manifest": str(manifest), "sessions": 1, "results_dir": "results"},
        "display": {"width_px": SCREEN[0], "height_px": SCREEN[1], "fullscreen": True,
                    "measure_refresh": False, "background_rgb255": list(BG)},
        "timing": {"timeout_s": 3.0, "pause_s": 0.3, "end_s": 0.0},
    }
    for name, table in sections.items():
        base.setdefault(name, {}).update(table)
    lines = []
    for name, table in base.items():
        lines.append(f"[{name}]")
        for k, v in table.items():
            lines.append(f"{k} = {_toml(v)}")
    path = Path(root) / "config" / "test.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def _display_works(name: str) -> bool:
    try:
        from Xlib import display
        display.Display(name).close()
        return True
    except Exception:
        return False


def xvfb():
    """Yield a DISPLAY name: a private Xvfb of SCREEN size, stopped afterwards."""
    exe = shutil.which("Xvfb")
    if exe is None:
        raise RuntimeError("Xvfb is not installed: run `make setup` (Debian package xvfb)")
    r, w = os.pipe()
    proc = subprocess.Popen([exe, "-displayfd", str(w), "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24",
                             "-nolisten", "tcp", "-noreset"], pass_fds=(w,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if not number:
        proc.kill()
        raise RuntimeError("Xvfb did not start")
    name = f":{number}"
    try:
        yield name
    finally:
        proc.terminate()
        proc.wait(10)


class XScreen:
    """Pixels of the X screen and XTest key presses, from outside the runner."""

    KEYSYMS = {"escape": "Escape", "space": "space", "return": "Return", "tab": "Tab"}

    def __init__(self, name: str):
        from Xlib import X, XK, display
        self._X, self._XK = X, XK
        self.d = display.Display(name)
        self.root = self.d.screen().root
        self._releases = []

    def grab(self, x, y, w, h) -> np.ndarray:
        img = self.root.get_image(x, y, w, h, self._X.ZPixmap, 0xFFFFFFFF)
        a = np.frombuffer(img.data, np.uint8).reshape(h, w, 4)
        return a[..., 2::-1].copy()            # BGRX -> RGB

    def pixel(self, x, y) -> tuple[int, int, int]:
        return tuple(int(v) for v in self.grab(x, y, 1, 1)[0, 0])

    def press(self, key: str, hold=0.04) -> float:
        """Press ``key`` now and release it ``hold`` s later; returns the time of the press.

        The release comes from a thread (with its own X connection), so the caller can
        watch the screen at once: the key being held does not delay the measurement.
        """
        from Xlib import display
        from Xlib.ext import xtest
        sym = self._XK.string_to_keysym(self.KEYSYMS.get(key, key))
        code = self.d.keysym_to_keycode(sym)
        assert code, f"no keycode for {key!r}"
        t = time.monotonic()
        xtest.fake_input(self.d, self._X.KeyPress, code)
        self.d.sync()

        def release():
            time.sleep(hold)
            d2 = display.Display(self.d.get_display_name())
            xtest.fake_input(d2, self._X.KeyRelease, code)
            d2.sync()
            d2.close()

        th = threading.Thread(target=release, daemon=True)
        th.start()
        self._releases.append(th)
        return t

    def flush(self) -> None:
        """Wait for pending key releases."""
        for th in self._releases:
            th.join()
        self._releases.clear()

    def type(self, text: str) -> None:
        for ch in text:
            self.press(ch)
            self.flush()

    def move_pointer(self, x, y) -> None:
        from Xlib.ext import xtest
        xtest.fake_input(self.d, self._X.MotionNotify, x=x, y=y)
        self.d.sync()

    def wait_for(self, pred, timeout: float, what: str, proc=None, interval=0.002) -> float:
        """Poll until ``pred()``; returns time.monotonic() right after the first success.

        ``self.last`` is then (lo, hi): the change happened after the previous (failing)
        poll began and before the successful one ended, whatever the polling latency.
        """
        end = time.monotonic() + timeout
        before = time.monotonic()
        while time.monotonic() < end:
            t0 = time.monotonic()
            if pred():
                t1 = time.monotonic()
                self.last = (before, t1)
                return t1
            before = t0
            if proc is not None and proc.poll() is not None:
                raise AssertionError(f"the runner exited ({proc.returncode}) while waiting for {what}")
            time.sleep(interval)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def pair_probe_points(size=(100, 100), gap=0):
    """Screen points at the centres of the left and right image (full-screen SCREEN window)."""
    cx, cy = SCREEN[0] // 2, SCREEN[1] // 2
    w = size[0]
    return (cx - gap // 2 - w // 2, cy), (cx + gap // 2 + w // 2, cy)


def runner(config, *args, env=None, **kw) -> subprocess.Popen:
    """``experiment run --no-gui`` in a subprocess on the test display."""
    cmd = [sys.executable, "-m", "experiment.cli", "run", "--config", str(config), *args]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
