"""manifest.csv: round trip and messages that name file, row and column."""
import pytest

from stimuli.manifest import ManifestError, NAMES, read_manifest, write_manifest


def _row(i=0, **kw):
    row = dict(stimulus_id=f"sphere-point-alu-eps{i:02d}", pair_kind="reduction", material="alu",
               object="sphere", illumination="point", eps=float(i), reference_png="a.png",
               test_png=f"b{i}.png", width=8, height=8, k=10, n_images=81, sigma1=1.5,
               sigma2=1.25, sigma3=0.5, exposure=1.0, btf_hash="h", scene_hash="s",
               reference_sha256="x", test_sha256="y")
    row.update(kw)
    return row


def test_round_trip(tmp_path):
    rows = [_row(3), _row(6, index_hash="ih", reference_exr="a.exr")]
    path = write_manifest(tmp_path / "manifest.csv", rows)
    back = read_manifest(path)
    assert [r["stimulus_id"] for r in back] == [r["stimulus_id"] for r in rows]
    assert back[1]["eps"] == 6.0 and back[1]["k"] == 10 and back[1]["index_hash"] == "ih"
    assert back[0]["index_hash"] is None
    assert set(back[0]) == set(NAMES)


@pytest.mark.parametrize("field, value, needle", [
    ("eps", "abc", "line 2, column 'eps': expected a number"),
    ("k", "1.5", "line 2, column 'k': expected an integer"),
    ("pair_kind", "other", "column 'pair_kind'"),
    ("material", "", "column 'material': empty"),
    ("sigma3", "nan", "expected a finite number"),
])
def test_bad_values_are_named(tmp_path, field, value, needle):
    path = write_manifest(tmp_path / "m.csv", [_row(3)])
    header, line = path.read_text().splitlines()
    cols = header.split(",")
    vals = line.split(",")
    vals[cols.index(field)] = value
    path.write_text(header + "\n" + ",".join(vals) + "\n")
    with pytest.raises(ManifestError, match="m.csv") as e:
        read_manifest(path)
    assert needle in str(e.value)


def test_duplicate_ids_and_missing_columns(tmp_path):
    with pytest.raises(ManifestError, match="duplicate"):
        write_manifest(tmp_path / "m.csv", [_row(3), _row(3)])
    p = tmp_path / "short.csv"
    p.write_text("stimulus_id,material\nx,alu\n")
    with pytest.raises(ManifestError, match="lacks column"):
        read_manifest(p)
