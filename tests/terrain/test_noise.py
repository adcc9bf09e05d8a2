"""Procedural noise: determinism, gather path = per-point path, no period, statistics."""

import numpy as np

from oins.terrain import noise


def test_deterministic_and_seed_dependent():
    x = np.linspace(-5e4, 5e4, 2000)
    y = np.linspace(3e4, -2e4, 2000)
    a = noise.fbm(x, y, 7, 900.0, 5)
    assert np.array_equal(a, noise.fbm(x, y, 7, 900.0, 5))
    assert not np.allclose(a, noise.fbm(x, y, 8, 900.0, 5))


def test_lattice_gather_equals_per_point_hashing():
    X, Y = np.meshgrid(np.arange(300) * 3.0 + 12345.0, np.arange(200) * 3.0 - 777.0)
    full = noise.gradient_noise(X / 40.0, Y / 40.0, 11)  # regular grid: gather path
    few = noise.gradient_noise(X[:5, :7] / 40.0, Y[:5, :7] / 40.0, 11)  # tiny input: per-point hashing
    assert np.array_equal(full[:5, :7], few)


def test_no_period_and_sane_statistics():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1e6, 1e6, 20000)
    y = rng.uniform(-1e6, 1e6, 20000)
    n = noise.gradient_noise(x, y, 3)
    assert 0.2 < n.std() < 0.4 and abs(n.mean()) < 0.02 and np.abs(n).max() <= 1.5
    # classic Perlin tables repeat every 256 cells; the hashed lattice does not
    for shift in (256.0, 1024.0, 65536.0):
        m = noise.gradient_noise(x + shift, y, 3)
        assert abs(np.corrcoef(n, m)[0, 1]) < 0.05
    # continuity: a tiny step changes the value a little
    d = noise.gradient_noise(x + 1e-6, y, 3) - n
    assert np.abs(d).max() < 1e-4


def test_ridged_range_and_hash_uniform():
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-1e5, 1e5, (2, 5000))
    r = noise.ridged(x, y, 5, 3000.0, 4)
    assert r.min() >= 0.0 and r.max() <= 1.0
    u = noise.hash_uniform(np.arange(100000), np.zeros(100000, np.int64), 9)
    assert 0.0 <= u.min() and u.max() < 1.0 and abs(u.mean() - 0.5) < 0.01
