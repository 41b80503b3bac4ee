"""The session runner in a real PsychoPy window under Xvfb, driven like an observer would.

Key presses are injected with XTest and the screen is read back through X from
outside the runner's process, so these tests see what an observer sees and
measure the protocol's durations (Section 6: at most 10 s per answer, a 2 s
pause) with an independent clock.  Tolerance: −1 frame / +0.3 s (docs/architecture.md, "Timing").
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from PIL import Image

from experiment.session_file import read_rows, session_files
from fixtures.experiment import (BG, SCREEN, XScreen, colour, make_stimuli, pair_probe_points, prompt, relax,
                                runner, write_config, xvfb)

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Xvfb and XTest are Linux-only")

FRAME = 1 / 60.0
EARLY, LATE = FRAME, 0.3              # tolerance of measured durations


@pytest.fixture(scope="module")
def display():
    yield from xvfb()


@pytest.fixture
def screen(display):
    s = XScreen(display)
    prompt()                   # the polls run before other jobs (the runner does not: fixtures.experiment)
    try:
        yield s
    finally:
        relax()
        s.flush()
        s.d.close()


@pytest.fixture
def env(display):
    e = dict(os.environ, DISPLAY=display)
    e.pop("WAYLAND_DISPLAY", None)
    return e


def stimulus_colours():
    return {colour("ref", k) for k in range(8)} | {colour("test", k) for k in range(32)}


class Observer:
    """Watches the two image positions and answers."""

    def __init__(self, screen, proc, size=(100, 100)):
        self.s, self.proc = screen, proc
        self.left, self.right = pair_probe_points(size)
        self.colours = stimulus_colours()

    def pair(self):
        return self.s.pixel(*self.left), self.s.pixel(*self.right)

    def showing(self) -> bool:
        left, right = self.pair()
        return left in self.colours and right in self.colours

    def wait_pair(self, timeout=30.0) -> float:
        return self.s.wait_for(self.showing, timeout, "the stimulus pair", self.proc)

    def wait_gone(self, timeout=30.0) -> float:
        return self.s.wait_for(lambda: not self.showing(), timeout, "the pair to disappear", self.proc)

    def start(self, timeout=60.0) -> float:
        """Press the start key until the first pair is on screen (the window takes a while to open)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise AssertionError(f"runner exited: {self.proc.communicate()}")
            if self.s.pixel(5, 5) == BG:       # the window is up
                self.s.press("space")
                try:
                    return self.s.wait_for(self.showing, 1.0, "first pair", self.proc)
                except AssertionError:
                    if self.proc.poll() is not None:
                        raise
            time.sleep(0.1)
        raise AssertionError("the session did not start")

    def answer(self, key, delay=0.15):
        """Wait for the pair, answer ``delay`` s later (answers before the onset flip do not count)."""
        t_on = self.wait_pair()
        time.sleep(delay)
        t_key = self.s.press(key)
        t_off = self.wait_gone()
        return t_on, t_key, t_off


def finish(proc, timeout=30):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def test_rows_per_trial_real_timeout_and_pause(tmp_path, screen, env):
    """The paper's 10 s timeout and 2 s pause, measured on the screen; one fsynced row per trial."""
    make_stimuli(tmp_path, materials=("alu",), eps=(3.0, 9.0))
    cfg = write_config(tmp_path, timing={"timeout_s": 10.0, "pause_s": 2.0})
    proc = runner(cfg, "--participant", "P01", "--session", "1", "--no-gui", env=env)
    obs = Observer(screen, proc)
    try:
        obs.start()
        on1 = screen.last
        time.sleep(0.2)                           # no one answers within 0.2 s of the onset
        t_key = screen.press("y")
        obs.wait_gone()
        off1 = screen.last
        obs.wait_pair()
        on2 = screen.last
        # the row of trial 1 is on disk before trial 2 starts, and only that row
        files = session_files(tmp_path / "results", "P01", "test")
        assert len(files) == 1 and len(read_rows(files[0])) == 1
        obs.wait_gone(timeout=15)             # no key: the timeout ends it
        off2 = screen.last
    finally:
        rc, out, err = finish(proc)
    assert rc == 0, err
    # Each screen change is bracketed by two polls, so each duration is known to an interval.
    pause = (on2[0] - off1[1], on2[1] - off1[0])
    shown = (off2[0] - on2[1], off2[1] - on2[0])
    print(f"measured on screen: pause {pause[0]:.4f}..{pause[1]:.4f} s (target 2), "
          f"timeout {shown[0]:.4f}..{shown[1]:.4f} s (target 10)")
    for (lo, hi), target in ((pause, 2.0), (shown, 10.0)):
        assert hi - lo < 0.1, "the screen polling was too slow to measure"
        assert hi >= target - EARLY and lo <= target + LATE
    rows = read_rows(files[0])
    assert [r["trial"] for r in rows] == [1, 2]
    assert rows[0]["response"] == "yes" and rows[0]["timed_out"] == 0
    # rt is from the onset flip: the press came 0.2 s after the pair appeared on screen
    assert t_key - on1[1] - 0.02 <= rows[0]["rt"] <= t_key - on1[0] + 0.02
    assert rows[1]["response"] == "no" and rows[1]["timed_out"] == 1 and rows[1]["rt"] is None
    # the runner's own measurements agree with the screen's
    assert 2.0 - EARLY <= rows[1]["pause_s"] <= 2.0 + LATE
    assert pause[0] - 0.05 <= rows[1]["pause_s"] <= pause[1] + 0.05
    assert abs((rows[1]["onset"] - rows[0]["onset"]) - (rows[0]["rt"] + rows[1]["pause_s"])) < 0.1
    for r in rows:
        assert r["observer"] == "human" and r["psychopy_version"].startswith("2026.2")
        assert (r["window_width_px"], r["window_height_px"]) == SCREEN
        assert r["timeout_s"] == 10.0 and r["pause_target_s"] == 2.0


def one_trial_screens(screen, env, cfg, participant, shots, size=(100, 100), probe=None):
    """Run a one-trial session with --screenshots, answer "no"; return (back buffer as saved, front screen)."""
    proc = runner(cfg, "--participant", participant, "--session", "1", "--no-gui", "--screenshots", str(shots),
                  env=env)
    obs = Observer(screen, proc, size=size)
    if probe is not None:
        obs.left, obs.right = probe
    try:
        obs.start()
        front = screen.grab(0, 0, *SCREEN)        # what is on the screen now
        time.sleep(0.15)
        screen.press("n")
        obs.wait_gone()
    finally:
        rc, out, err = finish(proc)
    assert rc == 0, err
    return np.asarray(Image.open(shots / f"{participant}_s1_t001.png").convert("RGB")), front


def test_screenshot_shows_both_images_at_their_positions(tmp_path, screen, env):
    make_stimuli(tmp_path, materials=("alu",), eps=(6.0,), size=(120, 80))
    cfg = write_config(tmp_path, display={"gap_px": 20})
    back, front = one_trial_screens(screen, env, cfg, "P02", tmp_path / "shots", (120, 80),
                                    pair_probe_points((120, 80), gap=20))
    row = read_rows(session_files(tmp_path / "results", "P02", "test")[0])[0]
    assert back.shape == (SCREEN[1], SCREEN[0], 3)
    ref, test = colour("ref", 0), colour("test", 0)
    left_c, right_c = (ref, test) if row["full_side"] == "left" else (test, ref)
    cx, cy = SCREEN[0] // 2, SCREEN[1] // 2
    for img in (back, front):
        # left image: x in [cx-10-120, cx-10), right: [cx+10, cx+10+120), y in [cy-40, cy+40)
        assert (img[cy - 40:cy + 40, cx - 130:cx - 10] == left_c).all()
        assert (img[cy - 40:cy + 40, cx + 10:cx + 130] == right_c).all()
        # the gap, the rows just outside and the columns just outside are background
        for region in (img[cy - 40:cy + 40, cx - 10:cx + 10], img[cy - 41, cx - 130:cx + 130],
                       img[cy + 40, cx - 130:cx + 130], img[cy - 40:cy + 40, cx - 131],
                       img[cy - 40:cy + 40, cx + 130], img[:100, :]):
            assert (region == BG).all()
        # the question is written below the pair
        band = img[cy + 40:, :]
        assert (band.max(axis=2) > 150).any()


def test_kill_mid_session_then_resume_continues_exactly_the_unanswered(tmp_path, screen, env):
    make_stimuli(tmp_path, materials=("alu", "wool"), eps=(3.0, 9.0, 15.0))      # 6 trials
    cfg = write_config(tmp_path, timing={"timeout_s": 8.0, "pause_s": 0.3})
    proc = runner(cfg, "--participant", "P03", "--session", "1", "--no-gui", env=env)
    obs = Observer(screen, proc)
    try:
        obs.start()
        for key in ("y", "n", "y"):
            obs.answer(key)
        obs.wait_pair()                          # trial 4 on screen
    finally:
        proc.kill()                              # SIGKILL: no cleanup runs
        proc.communicate()
    path = session_files(tmp_path / "results", "P03", "test")[0]
    rows = read_rows(path)
    assert [r["trial"] for r in rows] == [1, 2, 3]
    # What a kill during a write leaves: part of a line without its newline.
    torn = b"test,P03,1,4,main,sphere-point-wool-eps"
    with open(path, "ab") as f:
        f.write(torn)

    # Without --resume an existing session is refused.
    p2 = runner(cfg, "--participant", "P03", "--session", "1", "--no-gui", env=env)
    rc, _, err = finish(p2)
    assert rc == 2 and "--resume" in err and "Traceback" not in err

    proc = runner(cfg, "--participant", "P03", "--session", "1", "--no-gui", "--resume", env=env)
    obs = Observer(screen, proc)
    try:
        obs.start()
        for key in ("n", "y"):
            obs.answer(key)
        obs.answer("n")
    finally:
        rc, out, err = finish(proc)
    assert rc == 0, err
    assert "torn last line" in err
    sidecars = list(path.parent.glob(path.name + ".torn-*"))
    assert len(sidecars) == 1 and sidecars[0].read_bytes() == torn
    rows = read_rows(path)
    assert [r["trial"] for r in rows] == [1, 2, 3, 4, 5, 6]
    assert [r["response"] for r in rows] == ["yes", "no", "yes", "no", "yes", "no"]
    assert len({r["stimulus_id"] for r in rows}) == 6
    assert len({r["date"] for r in rows}) == 1                   # one session, one start
    assert all(a["onset"] < b["onset"] for a, b in zip(rows, rows[1:]))
    assert session_files(tmp_path / "results", "P03", "test") == [path]   # appended, no new file
    assert "resuming" in path.with_suffix(".log").read_text()


def test_escape_aborts_the_trial_and_shows_it_again(tmp_path, screen, env):
    make_stimuli(tmp_path, materials=("alu",), eps=(3.0, 9.0))
    # The config's display differs from the 800x600 screen: the runner must warn and record it.
    cfg = write_config(tmp_path, display={"width_px": 1600, "height_px": 1200})
    proc = runner(cfg, "--participant", "P04", "--session", "1", "--no-gui", "--age", "27",
                  "--vision", "corrected", env=env)
    obs = Observer(screen, proc)
    try:
        obs.start()
        first = obs.pair()
        screen.press("escape")
        obs.wait_gone()                           # the pause screen
        time.sleep(0.2)
        screen.press("space")                     # go on
        obs.wait_pair()
        assert obs.pair() == first                # the same trial again
        time.sleep(0.1)
        screen.press("n")
        obs.wait_gone()
        obs.wait_pair()                           # trial 2
        screen.press("escape")
        obs.wait_gone()
        time.sleep(0.2)
        screen.press("q")                         # stop the session
    finally:
        rc, out, err = finish(proc)
    assert rc == 0, err
    assert "the window is 800x600 px, the config says 1600x1200" in err
    assert "--resume" in err
    rows = read_rows(session_files(tmp_path / "results", "P04", "test")[0])
    assert len(rows) == 1 and rows[0]["trial"] == 1 and rows[0]["response"] == "no"
    assert rows[0]["age"] == 27 and rows[0]["vision"] == "corrected" and rows[0]["sex"] is None
    assert (rows[0]["screen_width_px"], rows[0]["window_width_px"]) == (1600, 800)
    assert rows[0]["pause_s"] >= 0.3 - EARLY


def test_start_dialog_asks_for_participant(tmp_path, screen, env):
    make_stimuli(tmp_path, materials=("alu",), eps=(3.0,))
    cfg = write_config(tmp_path)
    proc = runner(cfg, env=env)                   # no flags: the Qt dialog asks
    obs = Observer(screen, proc)
    try:
        def dialog_box():
            ys, xs = np.nonzero(screen.grab(0, 0, *SCREEN).max(axis=2) > 0)
            return (xs.min(), ys.min(), xs.max(), ys.max()) if len(xs) else None
        screen.wait_for(lambda: dialog_box() is not None, 60, "the start dialog", proc, interval=0.1)
        time.sleep(1.0)                           # let Qt finish laying it out
        x0, y0, x1, y1 = dialog_box()
        # With no window manager the keyboard follows the pointer; the first field has the focus.
        screen.move_pointer((x0 + x1) // 2, (y0 + y1) // 2)
        screen.type("p05")                   # (XTest sends keycodes: no shift)
        screen.press("return")
        obs.start()
        time.sleep(0.2)                           # answers before the onset flip are not taken
        screen.press("y")
        obs.wait_gone()
    finally:
        rc, out, err = finish(proc)
    assert rc == 0, err
    rows = read_rows(session_files(tmp_path / "results", "p05", "test")[0])
    assert [(r["participant"], r["session"], r["response"]) for r in rows] == [("p05", 1, "yes")]


def test_practice_then_catch_trials_are_shown_and_marked(tmp_path, screen, env):
    make_stimuli(tmp_path, materials=("alu",), eps=(3.0,))
    cfg = write_config(tmp_path, experiment={"practice_trials": 1, "catch_per_condition": 1})
    proc = runner(cfg, "--participant", "P06", "--session", "1", "--no-gui", env=env)
    obs = Observer(screen, proc)
    seen = []
    try:
        obs.start()
        seen.append(obs.pair())
        time.sleep(0.15)
        screen.press("y")                         # the practice trial
        obs.wait_gone()
        # "the practice is over": the start key, pressed until the next pair shows (a press
        # before that message is up is not the answer to it, and under load it comes late)
        obs.start()
        for key in ("n", "y"):
            obs.wait_pair()
            seen.append(obs.pair())
            obs.answer(key)
    finally:
        rc, out, err = finish(proc)
    assert rc == 0, err
    rows = read_rows(session_files(tmp_path / "results", "P06", "test")[0])
    assert [r["trial_type"] for r in rows[:1]] == ["practice"]
    assert sorted(r["trial_type"] for r in rows[1:]) == ["catch", "main"]
    for r, (left, right) in zip(rows, seen):
        if r["trial_type"] == "catch":          # the reference on both sides
            assert left == right == colour("ref", 0) and r["eps"] == 0.0 and r["pair_kind"] == "identical"
        else:
            assert {left, right} == {colour("ref", 0), colour("test", 0)}


def test_an_image_that_becomes_unreadable_stops_the_session_cleanly(tmp_path, screen, env):
    """The disk with the stimuli goes away mid-session: a clean stop, rows kept, the image and the
    resume command named (as Escape, then Q), no traceback."""
    make_stimuli(tmp_path, materials=("alu",), eps=(3.0, 9.0, 15.0))            # 3 trials
    cfg = write_config(tmp_path, timing={"timeout_s": 5.0, "pause_s": 0.3})
    proc = runner(cfg, "--participant", "P07", "--session", "1", "--no-gui", env=env)
    obs = Observer(screen, proc)
    try:
        obs.start()                               # trial 1 on screen: its images are decoded
        for png in (tmp_path / "stimuli").glob("*.png"):
            png.unlink()
        time.sleep(0.15)
        screen.press("y")                         # (if lost under load, the timeout answers "no")
    finally:
        rc, out, err = finish(proc)
    assert rc == 2 and "Traceback" not in err, err
    assert f"stimulus image {tmp_path / 'stimuli'}" in err and "cannot be read (FileNotFoundError" in err
    assert "of trial 2" in err and "1 of 3 trials answered, 2 left" in err
    assert "continue with: experiment run --config" in err and "--participant P07 --session 1 --resume" in err
    path = session_files(tmp_path / "results", "P07", "test")[0]
    assert [r["trial"] for r in read_rows(path)] == [1]
    assert "cannot be read" in path.with_suffix(".log").read_text()


@pytest.mark.parametrize("sig, status, said", [(signal.SIGTERM, 143, "terminated (SIGTERM)"),
                                                (signal.SIGINT, 130, "interrupted (Ctrl-C)")])
def test_sigterm_and_ctrl_c_keep_the_rows_and_print_the_resume_command(tmp_path, screen, env, sig, status, said):
    make_stimuli(tmp_path, materials=("alu",), eps=(3.0, 9.0, 15.0))
    cfg = write_config(tmp_path, timing={"timeout_s": 5.0, "pause_s": 0.3})
    proc = runner(cfg, "--participant", "P08", "--session", "1", "--no-gui", env=env)
    obs = Observer(screen, proc)
    try:
        obs.start()
        time.sleep(0.15)
        screen.press("y")
        obs.wait_gone()
        obs.wait_pair()                           # trial 2 on screen, trial 1 on disk
        proc.send_signal(sig)
    finally:
        rc, out, err = finish(proc)
    assert rc == status and "Traceback" not in err, err
    assert f"{said}: 1 of 3 trials answered, 2 left; continue with: experiment run --config" in err
    assert "--participant P08 --session 1 --resume" in err
    path = session_files(tmp_path / "results", "P08", "test")[0]
    assert [r["trial"] for r in read_rows(path)] == [1]
    assert said in path.with_suffix(".log").read_text()


#: Drives one SessionWindow: an answer key pressed while the pair is in the back buffer but
#: not yet flipped onto the screen, then one pressed after the onset flip.  The key is pressed
#: (XTest) inside the onset flip, before the real flip, and the flip waits until the keyboard
#: backend holds the press: no sleep decides the order.
_EARLY_KEY_DRIVER = r"""
import json, os, sys, time
from PIL import Image
from experiment.config import load_experiment_config
from experiment.window import SessionWindow
from fixtures.experiment import XScreen, colour

win = SessionWindow(load_experiment_config(sys.argv[1]))
screen = XScreen(os.environ["DISPLAY"])
img = Image.new("RGB", (100, 100), colour("ref", 0))

def press_and_wait():
    # Pressed again until the backend holds a press: a press whose release is also past
    # before the backend is polled can be lost (a first press, or under load).  Every press
    # here is on the same side of the flip, so which one is seen does not matter.
    end = time.monotonic() + 30
    while time.monotonic() < end:
        screen.press("y")                     # released 40 ms later, from another thread
        t = time.monotonic()
        while time.monotonic() - t < 0.5:
            if win.kb.getKeys(keyList=["y"], waitRelease=False, clear=False):
                return
            time.sleep(0.002)
        screen.flush()
    sys.exit("the key press never reached the keyboard backend")

out = {}
for when in ("before", "after"):
    win.load(img, img)
    win.prepare()
    real_flip = win.win.flip
    def onset_flip(*a, **k):
        win.win.flip = real_flip
        if when == "before":
            press_and_wait()                  # the pair is drawn, not yet on screen
            return real_flip(*a, **k)
        t = real_flip(*a, **k)
        press_and_wait()                      # the pair is on screen
        return t
    win.win.flip = onset_flip
    res = win.present()
    out[when] = dict(response=res.response, rt=res.rt, timed_out=res.timed_out)
    screen.flush()
    win.blank()
win.close()
print(json.dumps(out))
"""


def test_an_answer_pressed_before_the_pair_is_on_screen_is_dropped(tmp_path, env):
    """experiment/window.py drops an answer whose key went down before the onset flip: it
    cannot be an answer to the pair.  Without that check the early key would be the answer."""
    cfg = write_config(tmp_path, timing={"timeout_s": 1.0})
    driver = tmp_path / "driver.py"
    driver.write_text(_EARLY_KEY_DRIVER)
    r = subprocess.run([sys.executable, str(driver), str(cfg)], capture_output=True, text=True, timeout=120,
                       env=dict(env, PYTHONPATH=os.pathsep.join(sys.path)))
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["before"] == dict(response="no", rt=None, timed_out=True)    # dropped: the trial timed out
    assert got["after"]["response"] == "yes" and got["after"]["rt"] >= 0 and not got["after"]["timed_out"]


def _text_lines(band: np.ndarray) -> int:
    """Separate lines of bright (text) pixels in an image band, top to bottom."""
    rows = (band.max(axis=2) > 150).any(axis=1)
    return int(np.count_nonzero(rows[1:] & ~rows[:-1]) + rows[0])


def test_trial_screen_reminds_of_the_answer_keys(tmp_path, screen, env):
    """Under the question, on every trial screen, the keys: "Y = yes   N = no" (a line of its own)."""
    make_stimuli(tmp_path, materials=("alu",), eps=(6.0,), size=(120, 80))
    cfg = write_config(tmp_path, text={"question": "Any difference?"})
    back, front = one_trial_screens(screen, env, cfg, "P03", tmp_path / "shots", (120, 80))
    cy = SCREEN[1] // 2
    for img in (back, front):
        assert _text_lines(img[cy + 41:, :]) == 2          # the one-line question, then the reminder
        assert _text_lines(img[:cy - 40, :]) == 0          # nothing above the pair


def test_no_start_dialog_when_participant_and_session_are_given(tmp_path, screen, env):
    """The dialog asks only for what the command line did not give (age, sex, vision are options)."""
    make_stimuli(tmp_path, materials=("alu",), eps=(3.0,))
    cfg = write_config(tmp_path)
    proc = runner(cfg, "--participant", "P04", "--session", "1", env=env)     # no --no-gui
    obs = Observer(screen, proc)
    try:
        obs.start(timeout=40)                     # the window opens: no dialog waits for an answer
        time.sleep(0.2)
        screen.press("n")
        obs.wait_gone()
    finally:
        rc, out, err = finish(proc)
    assert rc == 0, err
    assert read_rows(session_files(tmp_path / "results", "P04", "test")[0])[0]["participant"] == "P04"


def test_the_start_dialog_marks_its_required_fields(env):
    """PsychoPy's dialog says fields with an asterisk are required: ours carry one.

    Run in a child process: importing PsychoPy's gui (Qt) here would stay in the test process."""
    script = """
import json, psychopy.gui
from experiment.window import start_dialog
fields = []
class FakeDlg:
    OK = False
    def __init__(self, title): pass
    def addField(self, key, label, required=False, **kw): fields.append((key, label, required))
    def show(self): return None
psychopy.gui.Dlg = FakeDlg
assert start_dialog({}, 2, "t") is None
print(json.dumps(fields))
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    fields = json.loads(r.stdout.strip().splitlines()[-1])
    marked = {key for key, label, _ in fields if label.rstrip().endswith("*")}
    assert marked == {"participant", "session"}
    assert {key for key, _, required in fields if required} <= marked


def _pair_with_margins(root, size=(120, 80), margin=20):
    """One pair whose images have a background band ``margin`` px wide at both sides
    and an 'object' between (stimuli's object_margin_px)."""
    import hashlib
    from stimuli.manifest import write_manifest
    w, h = size
    d = root / "stimuli"
    d.mkdir(parents=True, exist_ok=True)
    files = {}
    for kind, obj in (("ref", colour("ref", 0)), ("test", colour("test", 0))):
        a = np.full((h, w, 3), (0, 160, 0), np.uint8)          # the background (grass)
        a[:, margin:w - margin] = obj
        Image.fromarray(a).save(d / f"{kind}.png")
        files[kind] = hashlib.sha256((d / f"{kind}.png").read_bytes()).hexdigest()
    write_manifest(root / "manifest.csv", [dict(
        stimulus_id="sphere-grassplain-alu-eps06", pair_kind="reduction", material="alu", object="sphere",
        illumination="grassplain", eps=6.0, reference_png="stimuli/ref.png", test_png="stimuli/test.png",
        width=w, height=h, k=10, n_images=81, sigma1=1.0, sigma2=1.0, sigma3=0.5, exposure=1.0,
        btf_hash="b", scene_hash="s", reference_sha256=files["ref"], test_sha256=files["test"],
        object_margin_px=margin)])


def test_seam_strip_covers_the_backgrounds_at_the_seam_only(tmp_path, screen, env):
    """Issue 14, item 3: a neutral grey strip over the seam between the two images, on
    their backgrounds only; the images stay at native size and position."""
    _pair_with_margins(tmp_path)
    strip = (128, 128, 128)
    cfg = write_config(tmp_path, display={"seam_strip_px": 24, "seam_strip_rgb255": list(strip)})
    back, front = one_trial_screens(screen, env, cfg, "P07", tmp_path / "shots", (120, 80))
    row = read_rows(session_files(tmp_path / "results", "P07", "test")[0])[0]
    ref, test = colour("ref", 0), colour("test", 0)
    left_c, right_c = (ref, test) if row["full_side"] == "left" else (test, ref)
    cx, cy = SCREEN[0] // 2, SCREEN[1] // 2
    grass = (0, 160, 0)
    for img in (back, front):
        rows = img[cy - 40:cy + 40]
        assert (rows[:, cx - 12:cx + 12] == strip).all()                 # the strip, over the seam
        assert (rows[:, cx - 20:cx - 12] == grass).all() and (rows[:, cx + 12:cx + 20] == grass).all()
        assert (rows[:, cx - 100:cx - 20] == left_c).all() and (rows[:, cx + 20:cx + 100] == right_c).all()
        assert (rows[:, cx - 120:cx - 100] == grass).all() and (rows[:, cx + 100:cx + 120] == grass).all()
        assert (img[cy - 41, cx - 12:cx + 12] == BG).all() and (img[cy + 40, cx - 12:cx + 12] == BG).all()


def test_seam_strip_wider_than_the_background_refuses_to_start(tmp_path, env):
    _pair_with_margins(tmp_path, margin=10)
    cfg = write_config(tmp_path, display={"seam_strip_px": 24})
    proc = runner(cfg, "--participant", "P08", "--session", "1", "--no-gui", env=env)
    rc, out, err = finish(proc)
    assert rc == 2 and "Traceback" not in err
    assert "seam strip (display.seam_strip_px = 24) reaches 12 px" in err and "within 10 px" in err


def _answer_measured(screen, obs, keys):
    """Answer ``keys`` in turn; returns per trial the (lo, hi) of its onset and offset on screen."""
    out = []
    for key in keys:
        obs.wait_pair()
        on = screen.last
        time.sleep(0.15)
        screen.press(key)
        obs.wait_gone()
        out.append((on, screen.last))
    return out


def test_adaptive_session_in_the_window_pause_holds_with_the_update_inside_and_resume_replays(tmp_path, screen,
                                                                                               env):
    """design = "adaptive": QUEST+ updates and chooses the next eps in the 2 s pause (the paper's grid of
    psi parameters, the default [adaptive]); the pauses measured on the screen stay within -1 frame /
    +0.3 s; after a kill, --resume replays the rows into the same posteriors and goes on."""
    from experiment.adaptive import AdaptiveRun, ParamGrid
    from experiment.config import load_experiment_config
    from experiment.schedule import schedule_for
    from stimuli.manifest import read_manifest
    make_stimuli(tmp_path, materials=("alu", "wool"), eps=(2.0, 4.0, 6.0, 9.0, 13.0))
    cfg_path = write_config(tmp_path, experiment={"design": "adaptive", "trials_per_observer": 6,
                                                  "catch_per_condition": 1},
                            timing={"timeout_s": 8.0, "pause_s": 2.0})
    proc = runner(cfg_path, "--participant", "P09", "--session", "1", "--no-gui", env=env)
    obs = Observer(screen, proc)
    try:
        obs.start()
        first = _answer_measured(screen, obs, ("y", "n", "y", "n"))
        obs.wait_pair()                          # trial 5 on screen
    finally:
        proc.kill()
        proc.communicate()
    path = session_files(tmp_path / "results", "P09", "test")[0]
    assert [r["trial"] for r in read_rows(path)] == [1, 2, 3, 4]
    proc = runner(cfg_path, "--participant", "P09", "--session", "1", "--no-gui", "--resume", env=env)
    obs = Observer(screen, proc)
    try:
        obs.start()
        second = _answer_measured(screen, obs, ("n", "y", "y", "n"))
    finally:
        rc, out, err = finish(proc)
    assert rc == 0, err
    rows = read_rows(path)
    assert [r["trial"] for r in rows] == list(range(1, 9)) and {r["design"] for r in rows} == {"adaptive"}
    assert [r["response"] for r in rows] == ["yes", "no", "yes", "no", "no", "yes", "yes", "no"]
    # the pauses between answered trials of one run, on the screen and as recorded
    for run in (first, second):
        for (_, off), (on, _) in zip(run, run[1:]):
            lo, hi = on[0] - off[1], on[1] - off[0]
            assert hi - lo < 0.1, "the screen polling was too slow to measure"
            assert hi >= 2.0 - EARLY and lo <= 2.0 + LATE, (lo, hi)
    for r in rows:              # the first of a run too: the posteriors are made before the window opens
        assert 2.0 - EARLY <= r["pause_s"] <= 2.0 + LATE
    # the eps shown are QUEST+'s choices from the answers before them, across the kill
    cfg = load_experiment_config(cfg_path)
    mrows = read_manifest(tmp_path / "manifest.csv")
    schedule = schedule_for(mrows, "P09", rows[0]["schedule_seed"], cfg.experiment)
    assert AdaptiveRun(mrows, ParamGrid.from_config(cfg.adaptive)).replay(schedule, rows) == []
    assert sum(r["trial_type"] == "catch" for r in rows) == 2
