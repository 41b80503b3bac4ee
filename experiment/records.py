"""The session file: ``results/{participant}_{expName}_{date}.csv``, one row per trial.

This is the contract between the runner (and the simulated observers, which
write exactly the same files) and the analysis.  Every row is complete on its
own: condition, response and the display and software it was collected with,
so that a file copied out of context still says what it is.

Pure Python; importing it pulls in neither PsychoPy nor a renderer.
"""
from __future__ import annotations

from dataclasses import dataclass

TRIAL_TYPES = ("main", "catch", "practice")
RESPONSES = ("yes", "no")
SIDES = ("left", "right")


@dataclass(frozen=True)
class Field:
    name: str
    type: type
    doc: str
    required: bool = True


#: Columns of a session file, in order.  ``required=False`` fields may be empty.
FIELDS: tuple[Field, ...] = (
    Field("exp_name", str, "experiment name from the config ([experiment] name)"),
    Field("participant", str, "participant id (letters, digits, '-', '_')"),
    Field("session", int, "session number, 1-based"),
    Field("trial", int, "trial number within the session, 1-based, in presentation order"),
    Field("trial_type", str, "main | catch (identical pair) | practice"),
    Field("stimulus_id", str, "stimulus_id of the manifest row shown"),
    Field("pair_kind", str, "pair_kind of the manifest row"),
    Field("material", str, "condition: material"),
    Field("object", str, "condition: object"),
    Field("illumination", str, "condition: illumination"),
    Field("eps", float, "condition: ε (0 for catch trials)"),
    Field("full_side", str, "left | right: where the reference (full-data) image was shown"),
    Field("response", str, "yes | no ('no' when timed out)"),
    Field("rt", float, "response time in s from the onset flip (empty when timed out)", required=False),
    Field("timed_out", int, "1 when no key came within the timeout, else 0"),
    Field("onset", float, "onset flip time in s on the session clock"),
    Field("pause_s", float, "measured blank pause before this trial, s (empty for the first)", required=False),
    Field("schedule_seed", int, "seed of the randomised order (from participant and config)"),
    Field("manifest", str, "path of the stimuli manifest"),
    Field("manifest_sha256", str, "SHA-256 of the manifest file"),
    Field("date", str, "session start, ISO 8601 local time"),
    Field("screen_width_px", int, "configured display width, px"),
    Field("screen_height_px", int, "configured display height, px"),
    Field("refresh_hz", float, "configured refresh rate, Hz"),
    Field("gamma", float, "configured display gamma"),
    Field("viewing_distance_m", float, "configured viewing distance, m"),
    Field("screen_width_cm", float, "configured visible screen width, cm"),
    Field("object_deg", float, "configured visual angle of the object, degrees"),
    Field("window_width_px", int, "actual window width, px", required=False),
    Field("window_height_px", int, "actual window height, px", required=False),
    Field("measured_refresh_hz", float, "measured frame rate, Hz (empty when not measured)", required=False),
    Field("timeout_s", float, "configured response timeout, s"),
    Field("pause_target_s", float, "configured pause, s"),
    Field("observer", str, "human | simulated:weibull | simulated:image"),
    Field("psychopy_version", str, "PsychoPy version (empty for simulated observers)", required=False),
    Field("python_version", str, "Python version"),
    Field("app_version", str, "version of this package"),
    Field("age", int, "optional, from the start dialog", required=False),
    Field("sex", str, "optional, from the start dialog", required=False),
    Field("vision", str, "optional: normal | corrected", required=False),
)
NAMES = tuple(f.name for f in FIELDS)


def result_filename(participant: str, exp_name: str, date: str) -> str:
    """PsychoPy's naming convention: ``{participant}_{expName}_{date}.csv``."""
    return f"{participant}_{exp_name}_{date}.csv"
