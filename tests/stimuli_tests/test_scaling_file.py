"""stimuli.scaling_file: the analysis' scaling.json -> εσ = min(s·σ3, cap) (Sections 7-9)."""
import json
import math

import pytest

from stimuli.scaling_file import ScalingFileError, load_scaling


def _write(tmp_path, **over):
    d = {"format": "btf-reduction-scaling", "version": 1, "criterion_p": 0.25, "metric": "sigma3",
         "metric_units": "sd", "cap": 6.0, "object": "sphere",
         "s": {"point": 0.45, "grace": 0.62, "grassplain": None},
         "samples": [{"material": "alu", "sigma3": 72.25}]}
    d.update(over)
    p = tmp_path / "scaling.json"
    p.write_text(json.dumps(d))
    return p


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
    assert "extra" and sc.extra["samples"][0]["material"] == "alu"
    assert "point" in sc.describe(16.0, "point") and "cap 6" in sc.describe(16.0)


def test_variance_units_and_no_cap(tmp_path):
    sc = load_scaling(_write(tmp_path, metric_units="variance", cap=None))
    assert sc.eps_sigma(16.0, "point") == pytest.approx(0.45 * 16)
    assert sc.eps_sigma(400.0, "grace") == pytest.approx(0.62 * 400)


@pytest.mark.parametrize("over, field", [
    ({"format": "something"}, "format"),
    ({"version": 2}, "version"),
    ({"metric_units": "stddev"}, "metric_units"),
    ({"s": {"point": "high"}}, "s.point"),
    ({"s": {"point": -1}}, "s.point"),
    ({"s": {}}, "s:"),
    ({"s": {"point": None}}, "s:"),
    ({"cap": 0}, "cap"),
    ({"cap": "six"}, "cap"),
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
    with pytest.raises(ScalingFileError, match="not valid JSON"):
        load_scaling(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ScalingFileError, match="JSON object"):
        load_scaling(bad)


def test_unknown_or_null_illumination(tmp_path):
    sc = load_scaling(_write(tmp_path))
    with pytest.raises(ScalingFileError, match=r"s\.st_peters: no such illumination"):
        sc.eps_sigma(16.0, "st_peters")
    with pytest.raises(ScalingFileError, match=r"s\.grassplain: null"):
        sc.eps_sigma(16.0, "grassplain")
    with pytest.raises(ValueError):
        sc.eps_sigma(-1.0, "point")
    assert math.isfinite(sc.eps_sigma(0.0))
