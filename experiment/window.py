"""The PsychoPy window of the yes/no experiment (Section 6).  The only module that imports PsychoPy.

What the paper's procedure needs from the screen, and how it is done here:

* the pair "displayed simultaneously, side-by-side" on dark grey: two
  ``ImageStim`` in ``pix`` units at the images' own size and without
  interpolation, so the sRGB PNGs reach the display pixel for pixel; the
  window is opened with the operating system's gamma table (no ``setGamma``:
  the stimuli are already encoded for the gamma-2.2 display);
* "a yes-no question", answered with keys read by PsychoPy's ``ptb`` keyboard
  backend (``event`` is broken for key lists in 2026.2), the response time
  taken from the key's own time stamp minus the onset flip;
* "up to a maximum of 10 seconds; after this time, the response was always
  recorded as 'no'": the trial ends when the clock (not a frame count, which
  is meaningless on a virtual display) reaches the timeout after the onset;
* "a pause of two seconds between stimulus presentations": a blank screen from
  the offset flip until the next onset flip, which is called at the target
  time, so the pause lies in [pause, pause + 1 frame]; the caller loads the
  next images meanwhile;
* an answer key pressed before the onset flip (its time stamp before the onset)
  is not an answer to the pair and is dropped.

The protocol itself (what happens in which order, what is written when, and
reading the images) is in :mod:`experiment.run`; this class only draws, flips and
reads keys.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from psychopy import core, logging, monitors, visual  # noqa: E402  (the reason this module exists)
from psychopy.hardware import keyboard

_POLL_S = 0.002           # key polling interval; key times come from the backend, not from polling


@dataclass
class Outcome:
    """What happened on one trial screen."""
    response: str | None      # "yes" | "no" | None when aborted
    rt: float | None          # s from the onset flip; None when timed out or aborted
    timed_out: bool
    aborted: bool             # the quit key was pressed during the trial
    onset: float              # onset flip time, PsychoPy clock (s)
    offset: float | None      # blank flip that ended the trial, PsychoPy clock (s)


class SessionWindow:
    """One full-screen (or windowed) PsychoPy window for one session."""

    def __init__(self, cfg, screenshot_dir=None):
        self.cfg = cfg
        d, self.keys, self.text = cfg.display, cfg.keys, cfg.text
        # A monitor without calibration: PsychoPy then keeps the OS gamma table.  Its geometry
        # is the config's, so PsychoPy's own logs report the paper's 0.9 m and 40.6 cm.
        level = logging.console.level
        logging.console.setLevel(logging.ERROR)   # not "Monitor specification not found": intended
        try:
            mon = monitors.Monitor("btf_lab_uncalibrated", width=d.screen_width_cm,
                                   distance=d.viewing_distance_m * 100.0, autoLog=False)
        finally:
            logging.console.setLevel(level)
        mon.setSizePix((d.width_px, d.height_px))
        self.win = visual.Window(size=(d.width_px, d.height_px), fullscr=d.fullscreen, screen=d.screen,
                                 monitor=mon, units="pix", color=list(d.background_rgb255),
                                 colorSpace="rgb255", allowGUI=False, checkTiming=False,
                                 waitBlanking=True, title=cfg.experiment.name)
        self.win.mouseVisible = False
        self.kb = keyboard.Keyboard(backend="ptb")
        self._stims = [visual.ImageStim(self.win, units="pix", interpolate=False) for _ in range(2)]
        self._question = self._text_stim(self.text.question)
        # the answer keys under the question, so an observer never has to remember them
        self._reminder = self._text_stim(self._fmt(self.text.keys_reminder)) if self.text.keys_reminder else None
        self._shot_dir = Path(screenshot_dir) if screenshot_dir else None
        if self._shot_dir:
            self._shot_dir.mkdir(parents=True, exist_ok=True)
        self.frame_rate = None
        self._prepared = False
        self._strip = None

    # --- helpers ----------------------------------------------------------------------

    def _text_stim(self, text, y=0.0):
        d = self.cfg.display
        return visual.TextStim(self.win, text=text, pos=(0, y), height=d.text_height_px,
                               color=list(d.text_rgb255), colorSpace="rgb255",
                               wrapWidth=0.8 * self.win.size[0], units="pix")

    def now(self) -> float:
        return core.getTime()

    def _idle(self) -> None:
        # Keep the window responsive to its window manager (key times come from the
        # ptb backend, so the polling interval does not limit their precision).
        try:
            self.win.winHandle.dispatch_events()
        except Exception:  # pragma: no cover - a backend without pyglet events
            pass
        time.sleep(_POLL_S)

    def _fmt(self, text: str) -> str:
        k = self.keys
        return text.format(question=self.text.question, yes=" / ".join(k.yes).upper(),
                           no=" / ".join(k.no).upper(), timeout=self.cfg.timing.timeout_s,
                           start=k.start.upper(), confirm_quit=k.confirm_quit.upper(),
                           resume=k.resume.upper(), quit=k.quit.upper())

    # --- the display check -------------------------------------------------------------

    def check(self) -> list[str]:
        """Warnings where the actual window differs from the configured display."""
        d = self.cfg.display
        out = []
        w, h = (int(v) for v in self.win.size)
        if (w, h) != (d.width_px, d.height_px):
            out.append(f"the window is {w}x{h} px, the config says {d.width_px}x{d.height_px} "
                       f"(display.width_px/height_px): the visual angle of the objects is not "
                       f"{d.object_deg:g} deg")
        if d.measure_refresh:
            fps = self.win.getActualFrameRate(nIdentical=10, nMaxFrames=120, nWarmUpFrames=10, threshold=1)
            self.frame_rate = fps
            if fps is None:
                out.append("the frame rate could not be measured (frame intervals are not stable)")
            elif abs(fps - d.refresh_hz) > 1.0:
                out.append(f"the measured frame rate is {fps:.1f} Hz, the config says "
                           f"{d.refresh_hz:g} Hz (display.refresh_hz)")
        if not getattr(self.win, "useNativeGamma", True):
            out.append("PsychoPy applies a gamma correction; the stimuli expect the display's own gamma")
        return out

    @property
    def size(self) -> tuple[int, int]:
        return int(self.win.size[0]), int(self.win.size[1])

    # --- screens -----------------------------------------------------------------------

    def blank(self) -> float:
        """Show the background only; returns the flip time (the start of a pause)."""
        self._prepared = False
        return self.win.flip()

    def wait_until(self, t: float) -> bool:
        """Blank until PsychoPy time ``t``; False if the quit key was pressed meanwhile."""
        self.kb.clearEvents()
        while self.now() < t:
            if self.kb.getKeys(keyList=[self.keys.quit], waitRelease=False):
                return False
            self._idle()
        return True

    def message(self, text: str, keys: list[str], timeout: float | None = None) -> str | None:
        """Show ``text`` until one of ``keys`` (its name is returned) or ``timeout`` s (None)."""
        stim = self._text_stim(self._fmt(text))
        self._prepared = False               # the flip below clears a prepared pair
        stim.draw()
        self.kb.clearEvents()
        t0 = self.win.flip()
        while timeout is None or self.now() - t0 < timeout:
            got = self.kb.getKeys(keyList=list(keys), waitRelease=False)
            if got:
                return got[0].name
            self._idle()
        return None

    def confirm_quit(self) -> bool:
        """The pause screen after the quit key: True to stop, False to go on."""
        k = self.keys
        return self.message(self.text.paused, [k.confirm_quit, k.resume]) == k.confirm_quit

    # --- the trial ---------------------------------------------------------------------

    def load(self, left, right, shot_name: str | None = None) -> None:
        """Place the pair (two decoded RGB PIL images): side by side, centred, at native size."""
        d = self.cfg.display
        imgs = [left, right]
        (wl, hl), (wr, hr) = imgs[0].size, imgs[1].size
        half_gap = d.gap_px / 2.0
        for stim, im, x in zip(self._stims, imgs, (-(half_gap + wl / 2.0), half_gap + wr / 2.0)):
            stim.image = im
            stim.size = im.size
            stim.pos = (x, 0.0)
        self._strip = seam_strip(self.win, d, (hl, hr))
        # The question and, half a line under it, the key reminder sit in the middle of the
        # band below the images.
        win_h = self.size[1]
        band = (win_h - max(hl, hr)) / 2.0
        centre = -(max(hl, hr) / 2.0 + max(band, d.text_height_px) / 2.0)
        if self._reminder is None:
            self._question.pos = (0.0, centre)
        else:
            th = float(d.text_height_px)
            qh = float(self._question.boundingBox[1]) if self._question.boundingBox else th
            block = qh + 0.5 * th + th                      # question, half a line, reminder
            yq = centre + block / 2.0 - qh / 2.0
            self._question.pos = (0.0, yq)
            self._reminder.pos = (0.0, yq - qh / 2.0 - 0.5 * th - th / 2.0)
        if self._shot_dir and shot_name:
            # Drawn and read back from the back buffer now, during the pause, so that
            # saving the picture does not delay the onset flip.
            self._draw_trial()
            self.win.getMovieFrame(buffer="back").save(self._shot_dir / f"{shot_name}.png")
            self.win.clearBuffer()

    def _draw_trial(self) -> None:
        for stim in self._stims:
            stim.draw()
        if self._strip is not None:
            self._strip.draw()
        self._question.draw()
        if self._reminder is not None:
            self._reminder.draw()

    def prepare(self) -> None:
        """Draw the loaded pair into the back buffer now, so that the onset flip is all that is left."""
        self._draw_trial()
        self._prepared = True

    def present(self) -> Outcome:
        """Show the loaded pair until a yes/no key, the quit key or the timeout."""
        k, timeout = self.keys, self.cfg.timing.timeout_s
        answer_keys = list(k.yes) + list(k.no)
        if not self._prepared:
            self._draw_trial()
        self._prepared = False
        self.kb.clearEvents()
        self.win.callOnFlip(self.kb.clock.reset)
        onset = self.win.flip()
        while True:
            for key in self.kb.getKeys(keyList=answer_keys + [k.quit], waitRelease=False):
                if key.name == k.quit:         # any time after clearEvents(), even during the flip
                    return Outcome(None, None, False, True, onset, None)
                if key.tDown < onset:          # an answer pressed before the pair was on screen
                    continue
                response = "yes" if key.name in k.yes else "no"
                rt = float(key.tDown - onset)
                return Outcome(response, rt, False, False, onset, self.blank())
            if self.now() - onset >= timeout:
                return Outcome("no", None, True, False, onset, self.blank())
            self._idle()

    def close(self) -> None:
        try:
            self.win.close()
        except Exception:  # pragma: no cover - closing a window that is already gone
            pass


def seam_strip(win, display, heights):
    """The neutral grey strip over the seam of a side-by-side pair, or None (no strip).

    Centred on the window's vertical centre line, where the two images meet, as wide as
    ``display.seam_strip_px`` and as high as the lower image, in whole pixels: the images
    keep their native size and position, and the strip covers only their inner edges'
    background (``experiment.run.check_images`` compares its reach with the manifest's
    ``object_margin_px``).
    """
    if display.seam_strip_reach_px == 0:
        return None
    return visual.Rect(win, width=display.seam_strip_px, height=min(heights), pos=(0, 0), units="pix",
                       fillColor=list(display.seam_strip_rgb255), colorSpace="rgb255", lineWidth=0,
                       interpolate=False)


def start_dialog(defaults: dict, sessions: int, title: str) -> dict | None:
    """The start dialog: participant and session, optionally age, sex and vision.

    Returns the values typed (strings; empty = not given) or None when cancelled.
    The paper reports its observers' sex, age and "normal or corrected to normal vision".
    """
    from psychopy import gui

    dlg = gui.Dlg(title=title)
    # PsychoPy's dialog says "fields with an asterisk (*) are required" but marks none itself
    dlg.addField("participant", label="Participant id *", initial=defaults.get("participant") or "",
                 required=True)
    session_choices = [str(s) for s in range(1, sessions + 1)]
    dlg.addField("session", label="Session *", choices=session_choices,
                 initial=str(defaults.get("session") or 1))
    dlg.addField("age", label="Age (optional)", initial="" if defaults.get("age") is None else str(defaults["age"]))
    dlg.addField("sex", label="Sex (optional)", choices=["", "female", "male", "other"],
                 initial=defaults.get("sex") or "")
    dlg.addField("vision", label="Vision (optional)", choices=["", "normal", "corrected"],
                 initial=defaults.get("vision") or "")
    data = dlg.show()
    if not dlg.OK or data is None:
        return None
    return {key: ("" if data[key] is None else str(data[key]).strip())
            for key in ("participant", "session", "age", "sex", "vision")}


# PsychoPy's own console log repeats what our messages say; keep its warnings only.
logging.console.setLevel(logging.WARNING)
