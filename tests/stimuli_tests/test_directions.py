import numpy as np
import pytest

from stimuli.materials.directions import (UBO_RING_COUNT, Directions, angles_to_vector, flat_index,
                                          hemi_dist, hemi_dist_matrix, ring_subset, split_index, ubo81,
                                          vector_to_angles)


def test_ubo81_rings_and_order():
    d = ubo81()
    assert len(d) == 81
    counts = [int(np.sum(d.theta == t)) for t in (0, 15, 30, 45, 60, 75)]
    assert counts == list(UBO_RING_COUNT)
    # pole first, then ring by ring with phi rising
    assert d.theta[0] == 0 and np.all(np.diff(d.theta) >= 0)
    for t in np.unique(d.theta):
        assert np.all(np.diff(d.phi[d.theta == t]) > 0)
    assert d.phi[1:7].tolist() == [0, 60, 120, 180, 240, 300]
    assert np.isclose(d.phi[-1], 360 - 15)


def test_vectors_are_unit_and_round_trip():
    d = ubo81()
    v = d.vectors
    assert np.allclose(np.linalg.norm(v, axis=1), 1)
    assert np.allclose(v[0], [0, 0, 1])
    # phi = 0 points along s, phi = 90 along t
    assert np.allclose(angles_to_vector(90, 0), [1, 0, 0], atol=1e-12)
    assert np.allclose(angles_to_vector(90, 90), [0, 1, 0], atol=1e-12)
    th, ph = vector_to_angles(v)
    assert np.allclose(th, d.theta)
    assert np.allclose(ph[1:], d.phi[1:])


def test_index_of_round_trip_and_pole():
    d = ubo81()
    for k in range(81):
        assert d.index_of(d.theta[k], d.phi[k]) == k
    assert d.index_of(0, 123.0) == 0  # any phi names the pole
    assert d.index_of(75, 359.99) == d.index_of(75, 0)
    with pytest.raises(KeyError):
        d.index_of(20, 0)


def test_flat_index_round_trip_with_ni_ne_nv():
    ni, nv = 13, 7
    i, v = np.meshgrid(np.arange(ni), np.arange(nv), indexing="ij")
    m = flat_index(i, v, ni)
    assert sorted(m.ravel().tolist()) == list(range(ni * nv))
    i2, v2 = split_index(m, ni)
    assert np.array_equal(i2, i) and np.array_equal(v2, v)
    assert flat_index(2, 3, ni) == 3 * ni + 2


def test_hemi_dist():
    d = ubo81()
    D = hemi_dist_matrix(d)
    assert np.array_equal(D, D.T)
    assert np.all(np.diag(D) == 0)
    # opposite grazing directions are far, a 15 degree step is close
    a = d.index_of(75, 0)
    b = d.index_of(75, 180)
    assert np.isclose(D[a, b], 2 * np.sin(np.radians(75)))
    assert np.isclose(hemi_dist(d.vectors[0], d.vectors[1]), 2 * np.sin(np.radians(7.5)))
    # eta = 0.8 corresponds to about 47 degrees
    assert np.isclose(2 * np.degrees(np.arcsin(0.4)), 47.16, atol=0.01)


def test_ring_subset_and_validation():
    s = ring_subset(ubo81(), 2)
    assert len(s) == 1 + 2 * 5
    assert sorted(set(s.theta.tolist())) == [0, 15, 30, 45, 60, 75]
    with pytest.raises(ValueError):
        Directions([0, 95], [0, 0])
    with pytest.raises(ValueError):
        Directions([0, 10], [0])
    assert Directions.from_dict(s.to_dict()) == s
