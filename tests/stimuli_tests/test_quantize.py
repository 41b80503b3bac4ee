"""`stimuli quantize`: orchestration, cache, outputs and figures (Section 5)."""
import csv
import logging

import numpy as np
import pytest

from stimuli import cli
from stimuli.reduction import quantize as Q
from stimuli.reduction import figures as QF
from stimuli.reduction import similarity as S
from stimuli.reduction import substitution as U

from test_similarity import real_like_btf

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    root = tmp_path_factory.mktemp("q")
    btf = real_like_btf(12, 8, 12, 12, seed=6)  # ni != nv
    return btf.save(root / "testmat.btf"), btf


def quantize(argv):
    """``stimuli quantize ARGV``: its exit status."""
    return cli.main(["quantize", *argv])


def is_png(path):
    return path.is_file() and path.stat().st_size > 200 and path.read_bytes()[:8] == PNG


def test_quantize_btf_matches_the_pieces(saved, tmp_path):
    path, btf = saved
    from stimuli.materials.btf import load
    b = load(path)
    res = Q.quantize_btf(b, [9, 3, 6, 3], 0.8, tmp_path)
    assert list(res.eps) == [3.0, 6.0, 9.0] and not res.from_cache
    sim = S.similarity_from_btf(btf)  # nothing skipped
    for e, I in zip(res.eps, res.indices):
        assert np.array_equal(I, U.substitution_index_reference(sim.A, b.ni, b.nv, b.views, e, 0.8))
    assert list(res.k) == [U.preserved_count(I) for I in res.indices]
    assert np.array_equal(res.index_for(6), res.indices[1])
    with pytest.raises(KeyError):
        res.index_for(4)


def test_cache_hit_and_miss(saved, tmp_path, caplog):
    path, _ = saved
    from stimuli.materials.btf import load
    b = load(path)
    first = Q.quantize_btf(b, [3, 6], 0.8, tmp_path)
    files = list((tmp_path / "quantize").glob("*.npz"))
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns
    with caplog.at_level(logging.INFO, logger="stimuli.quantize"):
        second = Q.quantize_btf(b, [6, 3], 0.8, tmp_path)
    assert second.from_cache and "cache hit" in caplog.text
    assert files[0].stat().st_mtime_ns == mtime
    assert np.array_equal(first.indices, second.indices) and np.array_equal(first.k, second.k)
    other = Q.quantize_btf(b, [3, 6], 0.5, tmp_path)  # another eta: another key
    assert not other.from_cache and len(list((tmp_path / "quantize").glob("*.npz"))) == 2


def test_cli_run_writes_outputs_and_reuses_cache(saved, tmp_path, capsys):
    path, btf = saved
    out, cache = tmp_path / "out", tmp_path / "cache"
    argv = [str(path), "--eps", "3", "6", "9", "12", "15", "18", "--eta", "0.8",
            "--out", str(out), "--cache-dir", str(cache)]
    assert quantize(argv) == 0
    first = capsys.readouterr().out
    assert "testmat" in first and "computed" in first
    folder = out / "quantize" / "testmat"
    for e in (3, 6, 9, 12, 15, 18):
        I = np.load(folder / f"index_eps{e}.npy")
        assert I.shape == (btf.n_images,) and I.dtype == np.int32
        assert is_png(folder / f"map_eps{e}.png")
    assert is_png(folder / "maps.png") and is_png(folder / "k_vs_eps.png")
    assert is_png(out / "quantize" / "k_vs_eps.png")
    rows = list(csv.DictReader(open(folder / "k.csv")))
    assert [r["eps"] for r in rows] == ["3", "6", "9", "12", "15", "18"]
    ks = [int(r["k"]) for r in rows]
    assert ks == sorted(ks, reverse=True) and all(r["n_images"] == str(btf.n_images) for r in rows)
    assert ks[0] == int(np.count_nonzero(np.load(folder / "index_eps3.npy") < 0))
    assert list(csv.DictReader(open(out / "quantize" / "k.csv"))) == rows
    assert not list(out.rglob(".*tmp-*"))  # atomic writes leave nothing behind
    assert quantize(argv) == 0
    assert "[cached]" in capsys.readouterr().out


def test_cli_user_errors_are_messages(tmp_path, capsys):
    def err_of(argv):
        assert quantize(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("stimuli: error: ") and len(err.strip().splitlines()) == 1, err
        return err
    assert "nope.btf" in err_of([str(tmp_path / "nope.btf"), "--out", str(tmp_path)])
    (tmp_path / "broken.btf").mkdir()
    assert "broken.btf" in err_of([str(tmp_path / "broken.btf"), "--out", str(tmp_path)])
    assert "--eps -1: thresholds must be finite" in err_of([str(tmp_path), "--eps", "-1", "--out", str(tmp_path)])
    assert "--eta nan" in err_of([str(tmp_path), "--eta", "nan", "--out", str(tmp_path)])
    assert "missing.toml" in err_of([str(tmp_path), "--config", str(tmp_path / "missing.toml")])
    assert "share an output name" in err_of([str(tmp_path / "a" / "m.btf"), str(tmp_path / "b" / "m.btf"),
                                             "--out", str(tmp_path)])
    assert not (tmp_path / "quantize").exists()         # nothing was written before the error


def test_unknown_material_names_it(tmp_path, capsys):
    assert quantize(["no_such_material_xyz", "--out", str(tmp_path), "--cache-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no_such_material_xyz" in err and "neither an existing file" in err and "Traceback" not in err


def test_map_orientation_rows_are_illumination():
    ni, nv = 5, 3
    I = np.full(ni * nv, -1)
    I[2 * ni + 4] = 0  # image (i=4, v=2) substituted
    rgb = QF.map_image(I, ni, nv)
    assert rgb.shape == (ni, nv, 3)
    assert tuple(rgb[4, 2]) == QF.SUBSTITUTED_RGB
    assert np.all(rgb[np.arange(ni) != 4].sum(-1) == 0) and np.all(rgb[:, :2].sum(-1) == 0)


def test_figures_are_written(tmp_path):
    I = np.full(20, -1)
    I[3:9] = 0
    p = QF.plot_substitution_map(I, 4, 5, tmp_path / "a" / "map.png")
    assert is_png(p)
    p = QF.plot_substitution_maps(np.stack([I, I]), [3, 6], 4, 5, tmp_path / "maps.png", title="x")
    assert is_png(p)
    p = QF.plot_k_vs_eps({"a": ([3, 6, 9], [50, 20, 5]), "b": ([3, 6], [40, 30])},
                         tmp_path / "k.png", n_images=81, log=True)
    assert is_png(p) and not list(tmp_path.rglob(".*tmp-*"))


def test_nested_method_is_its_own_cached_result_with_lstar_errors(saved, tmp_path):
    """[quantize] method = "nested": cached under its own key, nested preserved sets, Table 2's
    index at the smallest eps, and the mean L* error of each reconstruction kept beside it."""
    from stimuli.materials.btf import load
    b = load(saved[0])
    t2 = Q.quantize_btf(b, [3, 6, 9], 0.8, tmp_path)
    ne = Q.quantize_btf(b, [3, 6, 9], 0.8, tmp_path, method="nested")
    assert ne.key != t2.key and ne.method == "nested" and not ne.from_cache
    assert np.array_equal(ne.indices[0], t2.indices[0])
    for a, c in zip(ne.indices, ne.indices[1:]):
        assert not np.any((c < 0) & (a >= 0))
    again = Q.quantize_btf(b, [3, 6, 9], 0.8, tmp_path, method="nested")
    assert again.from_cache and np.array_equal(again.indices, ne.indices)
    np.testing.assert_allclose(again.lstar_error, ne.lstar_error)
    assert np.all(np.diff(ne.lstar_error) >= 0) and ne.lstar_error[0] == pytest.approx(t2.lstar_error[0])
    with pytest.raises(ValueError, match="method"):
        Q.quantize_btf(b, [3], 0.8, None, method="greedy")
