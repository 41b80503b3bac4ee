"""stimuli.scaling_file: scaling.json, its one writer and reader, and εσ = min(s·σ, cap) (Sections 7-9)."""
import json
import math

import numpy as np
import pytest

from stimuli.scaling_file import (DEFAULT_CAP, KEYS, Scaling, ScalingFileError, dumps, eps_sigma, load_scaling,
                                  save_scaling, sigma_metric)


def _write(tmp_path, drop=(), **over):
    d = {"format": "btf-reduction-scaling", "version": 1, "criterion_p": 0.25, "metric": "sigma3",
         "metric_units": "sd", "cap": 6.0, "object": "sphere",
         "s": {"point": 0.45, "grace": 0.62, "grassplain": None},
         "samples": [{"material": "alu", "sigma3": 72.25}]}
    d.update(over)
    for k in drop:
        del d[k]
    p = tmp_path / "scaling.json"
    p.write_text(json.dumps(d))
    return p


# ----------------------------------------------------------------------------- εσ and the σ units


def test_the_paper_cap():
    assert DEFAULT_CAP == 6.0 and Scaling({"point": 1.0}).cap == DEFAULT_CAP


def test_sigma_metric_sd_or_variance():
    assert sigma_metric(16.0, "sd") == 4.0 and isinstance(sigma_metric(16.0, "sd"), float)
    assert sigma_metric(16.0, "variance") == 16.0
    a = sigma_metric([4.0, 9.0, np.nan], "sd")
    assert a.shape == (3,) and list(a[:2]) == [2.0, 3.0] and math.isnan(a[2])    # unknown stays unknown
    with pytest.raises(ValueError, match="negative"):
        sigma_metric([4.0, -1.0], "sd")
    with pytest.raises(ValueError, match="sigma units"):
        sigma_metric(4.0, "stddev")


def test_eps_sigma_caps_and_broadcasts():
    assert eps_sigma(0.5, 8.0) == 4.0 and isinstance(eps_sigma(0.5, 8.0), float)
    assert eps_sigma(0.7, 20.0) == DEFAULT_CAP                          # 14 > 6: capped
    assert eps_sigma(0.7, 20.0, cap=None) == pytest.approx(14.0)
    assert eps_sigma(0.7, 20.0, cap=10.0) == 10.0
    assert math.isnan(eps_sigma(float("nan"), 20.0))                     # no fit: no prediction
    grid = eps_sigma(np.array([1.0, 2.5]), np.array([[1.0], [2.0], [3.0]]))
    assert grid.shape == (3, 2) and grid[2, 1] == 6.0 and grid[0, 0] == 1.0


def test_eps_sigma_sd_units_cap_and_mean(tmp_path):
    sc = load_scaling(_write(tmp_path))
    # sd: s multiplies sqrt(sigma3); sigma3 = 16 -> sd 4
    assert sc.eps_sigma(16.0, "point") == pytest.approx(0.45 * 4)
    assert sc.eps_sigma(16.0, "grace") == pytest.approx(0.62 * 4)
    # without an illumination: the mean of the finite ones (null grassplain is skipped)
    assert sc.eps_sigma(16.0) == pytest.approx((0.45 * 4 + 0.62 * 4) / 2)
    # the cap applies per illumination before the mean
    assert sc.eps_sigma(400.0, "grace") == 6.0
    assert sc.eps_sigma(400.0) == pytest.approx((min(0.45 * 20, 6) + 6.0) / 2)
    assert sc.extra["samples"][0]["material"] == "alu"
    assert "point" in sc.describe(16.0, "point") and "cap 6" in sc.describe(16.0)


def test_variance_units_and_no_cap(tmp_path):
    sc = load_scaling(_write(tmp_path, metric_units="variance", cap=None))
    assert sc.cap is None
    assert sc.eps_sigma(16.0, "point") == pytest.approx(0.45 * 16)
    assert sc.eps_sigma(400.0, "grace") == pytest.approx(0.62 * 400)


def test_a_file_without_cap_has_the_default_cap(tmp_path):
    """The one behaviour the two former readers disagreed on: absent cap = DEFAULT_CAP, null = uncapped."""
    p = _write(tmp_path, drop=("cap",), s={"point": 0.5})
    sc = load_scaling(p)
    assert sc.cap == DEFAULT_CAP
    assert sc.eps_sigma(400.0, "point") == 6.0 == sc.eps_sigma(400.0)      # 0.5·√400 = 10 > 6
    assert load_scaling(_write(tmp_path, cap=None, s={"point": 0.5})).eps_sigma(400.0) == pytest.approx(10.0)


# ----------------------------------------------------------------------------- s: null, all null, negative, NaN


def test_unknown_or_null_illumination(tmp_path):
    sc = load_scaling(_write(tmp_path))
    with pytest.raises(ScalingFileError, match=r"scaling\.json: s\.st_peters: no such illumination"):
        sc.eps_sigma(16.0, "st_peters")
    # a null s has no prediction: NaN from eps_sigma, an error from s_for (what `stimuli compress` checks)
    assert math.isnan(sc.eps_sigma(16.0, "grassplain"))
    with pytest.raises(ScalingFileError, match=r"scaling\.json: s\.grassplain: null"):
        sc.s_for("grassplain")
    assert sc.s_for("point") == 0.45
    with pytest.raises(ValueError, match="finite variance"):
        sc.eps_sigma(-1.0, "point")
    with pytest.raises(ValueError, match="finite variance"):
        sc.eps_sigma(float("nan"))
    assert sc.eps_sigma(0.0) == 0.0


def test_all_null_s_is_no_usable_scaling(tmp_path):
    p = _write(tmp_path, s={"point": None, "grace": None})
    with pytest.raises(ScalingFileError, match="no usable scaling") as e:
        load_scaling(p)
    assert str(p) in str(e.value) and "s:" in str(e.value)
    # a Scaling made in memory (the analysis' fit) with no finite s: the same rule when averaged
    with pytest.raises(ScalingFileError, match="no usable scaling"):
        Scaling({"point": float("nan")}).eps_sigma(16.0)


@pytest.mark.parametrize("bad", [-0.1, -1, "NaN", "Infinity", "high", True, [0.5]])
def test_negative_or_non_finite_s_is_refused(tmp_path, bad):
    p = tmp_path / "scaling.json"
    v = bad if bad not in ("NaN", "Infinity") else None
    text = json.dumps({"format": "btf-reduction-scaling", "version": 1, "metric_units": "sd",
                       "s": {"point": 0.5, "grace": v}})
    if bad in ("NaN", "Infinity"):                      # Python's json reads these non-standard literals
        text = text.replace('"grace": null', f'"grace": {bad}')
    p.write_text(text)
    with pytest.raises(ScalingFileError, match=r"s\.grace: expected a number >= 0 or null") as e:
        load_scaling(p)
    assert str(p) in str(e.value)


@pytest.mark.parametrize("over, field", [
    ({"format": "something"}, "format"),
    ({"version": 3}, "version"),
    ({"version": True}, "version"),
    ({"version": 2}, "degenerate: missing"),
    ({"version": 2, "degenerate": []}, "degenerate:"),
    ({"version": 2, "degenerate": {"st_peters": "why"}}, "degenerate.st_peters: not an illumination"),
    ({"version": 2, "degenerate": {"point": ""}}, "degenerate.point"),
    ({"metric_units": "stddev"}, "metric_units"),
    ({"metric_units": None}, "metric_units"),
    ({"s": {"point": "high"}}, "s.point"),
    ({"s": {"point": -1}}, "s.point"),
    ({"s": {}}, "s:"),
    ({"s": [0.5]}, "s:"),
    ({"s": {"point": None}}, "s:"),
    ({"cap": 0}, "cap"),
    ({"cap": -1}, "cap"),
    ({"cap": "six"}, "cap"),
    ({"cap": True}, "cap"),
    ({"criterion_p": 1.5}, "criterion_p"),
    ({"metric": 3}, "metric"),
    ({"object": None}, "object"),
])
def test_bad_fields_name_file_and_field(tmp_path, over, field):
    p = _write(tmp_path, **over)
    with pytest.raises(ScalingFileError) as e:
        load_scaling(p)
    assert str(p) in str(e.value) and field in str(e.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(ScalingFileError, match="no such scaling file"):
        load_scaling(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ScalingFileError, match="bad.json: not valid JSON"):
        load_scaling(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ScalingFileError, match="JSON object"):
        load_scaling(bad)
    bad.write_bytes(b"\xff\xfe{")
    with pytest.raises(ScalingFileError, match="not valid JSON"):
        load_scaling(bad)


# ----------------------------------------------------------------------------- writing


def test_save_load_round_trip_is_byte_identical(tmp_path):
    sc = Scaling({"point": 0.5, "grace": float("nan"), "grassplain": 0.7}, "variance", None, "sigma3", 0.25,
                 "bunny", {"family": "weibull", "samples": [{"material": "a", "sigma3": np.float64(64.0)}],
                           "created": "2008-01-01T00:00:00"})
    p = save_scaling(tmp_path / "out" / "scaling.json", sc)
    text = p.read_text(encoding="utf-8")
    assert text == dumps(sc) and not list(p.parent.glob(".*"))           # atomic: no temporary left
    d = json.loads(text)
    assert list(d)[:len(KEYS)] == list(KEYS) and list(d)[len(KEYS):] == ["family", "samples", "created"]
    assert d["s"] == {"point": 0.5, "grace": None, "grassplain": 0.7} and d["cap"] is None
    back = load_scaling(p)
    assert back.s["point"] == 0.5 and math.isnan(back.s["grace"]) and back.s["grassplain"] == 0.7
    assert (back.metric_units, back.cap, back.object, back.path) == ("variance", None, "bunny", str(p))
    assert back.extra["samples"] == [{"material": "a", "sigma3": 64.0}]
    assert dumps(back) == text                                         # load → save changes no byte
    assert back.eps_sigma(400.0, "point") == pytest.approx(200.0) and math.isnan(back.eps_sigma(400.0, "grace"))


def test_dumps_format_is_fixed():
    """The bytes ``analyze`` writes: one-space indent, header keys first, NaN never written."""
    text = dumps(Scaling({"point": 0.5}, extra={"n": np.int64(3)}))
    assert text == ('{\n "format": "btf-reduction-scaling",\n "version": 2,\n "criterion_p": 0.25,\n'
                    ' "metric": "sigma3",\n "metric_units": "sd",\n "cap": 6.0,\n "object": "sphere",\n'
                    ' "s": {\n  "point": 0.5\n },\n "degenerate": {},\n "n": 3\n}')
    with pytest.raises(TypeError, match="not JSON serialisable"):
        dumps(Scaling({"point": 0.5}, extra={"x": object()}))


# ----------------------------------------------------------------------------- degenerate s (version 2)


def test_version_1_files_still_load_with_no_s_marked(tmp_path):
    """A file written before the degenerate marks (version 1, no ``degenerate``, samples without
    ``eps_used``/``flags``) loads as before, is used as before, and is written back as version 2."""
    sc = load_scaling(_write(tmp_path))                              # version 1
    assert sc.degenerate == {} and sc.eps_sigma(16.0, "point") == pytest.approx(1.8)
    sc.check_not_degenerate()                                        # nothing to refuse
    d = json.loads(dumps(sc))
    assert d["version"] == 2 and d["degenerate"] == {}


def test_degenerate_s_round_trips_and_is_refused_where_used(tmp_path):
    why = "every input (3) is 'below' and enters as 0, so s = 0"
    p = save_scaling(tmp_path / "scaling.json", Scaling({"point": 0.0, "grace": 0.6}, degenerate={"point": why}))
    sc = load_scaling(p)
    assert sc.degenerate == {"point": why} and json.loads(p.read_text())["degenerate"] == {"point": why}
    assert dumps(sc) == p.read_text()
    sc.check_not_degenerate("grace")                                 # the sound s alone is fine
    for illum in ("point", None):                                    # the degenerate one, or the mean with it
        with pytest.raises(ScalingFileError, match="degenerate scaling") as e:
            sc.check_not_degenerate(illum, hint="pass --accept-degenerate")
        assert str(p) in str(e.value) and f"s.point: {why}" in str(e.value) and "--accept-degenerate" in str(e.value)
    assert "degenerate s(point) accepted" in sc.describe(16.0) and "accepted" not in sc.describe(16.0, "grace")


def test_the_writer_refuses_what_the_reader_would_refuse():
    """One contract: dumps() checks its text by load_scaling's rules."""
    import math
    from stimuli.scaling_file import Scaling, ScalingFileError, dumps
    ok = Scaling({"grace": 0.5, "point": math.nan}, "sd", 6.0)
    assert '"point": null' in dumps(ok)
    with pytest.raises(ScalingFileError, match="no usable scaling"):
        dumps(Scaling({"grace": math.nan}, "sd", 6.0))
    with pytest.raises(ScalingFileError, match=r"s\.grace: expected a number >= 0"):
        dumps(Scaling({"grace": -0.1}, "sd", 6.0))
