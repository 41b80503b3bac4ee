"""experiment.predictions_file: the contract of model/predicted_thresholds.csv, written and read back."""
import math

import pytest

from experiment import predictions_file as PF


def test_round_trip_sorted_and_exact(tmp_path):
    pred = {("wool", "sphere", "point"): (4.25, "ok"), ("alu", "sphere", "grace"): (0.1 + 0.2, "ok"),
            ("alu", "bunny", "grace"): (math.inf, "above"), ("alu", "sphere", "point"): (math.nan, "undefined")}
    path = PF.write(tmp_path, pred, "weibull")
    assert path == tmp_path / PF.PREDICTIONS_FILE == tmp_path / "model" / "predicted_thresholds.csv"
    assert path.read_text() == ("material,object,illumination,eps_hat,status,model\n"
                                "alu,bunny,grace,inf,above,weibull\n"
                                "alu,sphere,grace,0.30000000000000004,ok,weibull\n"
                                "alu,sphere,point,nan,undefined,weibull\n"
                                "wool,sphere,point,4.25,ok,weibull\n")
    back = PF.read(path)
    assert set(back) == set(pred)
    for key, (value, status) in pred.items():
        v, s, model = back[key]
        assert (v == value or (math.isnan(v) and math.isnan(value))) and s == status and model == "weibull"
    assert PF.write(tmp_path / "again", {k: v[:2] for k, v in back.items()}, "weibull").read_bytes() == \
        path.read_bytes()


def test_found_beside_the_session_files(tmp_path):
    PF.write(tmp_path / "res", {("alu", "sphere", "point"): (3.0, "ok")}, "image")
    files = [tmp_path / "res" / "a.csv", tmp_path / "res" / "b.csv", tmp_path / "other" / "c.csv"]
    assert PF.find(files) == [(tmp_path / "res" / PF.PREDICTIONS_FILE).resolve()]


def test_a_bad_file_names_row_and_column(tmp_path):
    path = PF.write(tmp_path, {("alu", "sphere", "point"): (3.0, "ok"), ("wool", "sphere", "point"): (4.0, "ok")},
                    "weibull")
    path.write_text(path.read_text().replace("4.0,ok", "four,ok"))
    with pytest.raises(PF.PredictionsFileError, match=r"predicted_thresholds.csv: line 3, column 'eps_hat': "
                                                      r"expected a number, got 'four'"):
        PF.read(path)
    path.write_text("material,object,eps_hat\nalu,sphere,3.0\n")
    with pytest.raises(PF.PredictionsFileError, match="header lacks column"):
        PF.read(path)
