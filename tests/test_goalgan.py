"""The GoalGAN start-state generator (zacl.curriculum.goalgan).

The learning tests use a toy with a known answer: states uniform in [-1, 1]^2, labelled
positive inside a disc of radius 0.3 around (0.5, 0.5) (about 7% of them). A trained
generator must put most of its samples in the disc. Every function is jitted once at module
level; all tests share small nets and as few distinct shapes as possible, so that the whole
file compiles a handful of programs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.curriculum import goalgan as gg

TRAIN = jax.jit(gg.train, static_argnames=("steps", "batch"))
STEP = jax.jit(gg.train_step, static_argnames=("batch",))
SAMPLE = jax.jit(gg.sample, static_argnames=("n",))
SET_SCALE = jax.jit(gg.set_scale)
BAND = jax.jit(gg.band_from_quantiles)
HIDDEN = (64, 64)
N, STEPS, BATCH, N_SAMPLES = 4000, 600, 256, 2000
TARGET, RADIUS = np.array([0.5, 0.5], np.float32), 0.3


# ---- helpers ------------------------------------------------------------------------------
def toy(key, n=N):
    x = jax.random.uniform(key, (n, 2), minval=-1.0, maxval=1.0)
    y = (jnp.linalg.norm(x - TARGET, axis=1) <= RADIUS).astype(jnp.float32)
    return x, y


def in_disc(s, center=TARGET, radius=RADIUS):
    return float(jnp.mean(jnp.linalg.norm(s - center, axis=1) <= radius))


def fresh(key, x, valid=None, dim=2, **kw):
    return gg.set_scale(gg.init_gan(key, dim, hidden=HIDDEN, **kw), x, valid)


def assert_finite(metrics):
    for k, v in metrics.items():
        assert np.all(np.isfinite(np.asarray(v))), k


# ---- learning on the toy ------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generator_learns_the_disc(seed):
    kx, ki, kt, ks = jax.random.split(jax.random.PRNGKey(seed), 4)
    x, y = toy(kx)
    base = float(jnp.mean(y))  # what uniform sampling over the data gets: ~7%
    state = fresh(ki, x)
    before = SAMPLE(state, ks, N_SAMPLES)
    state, m = TRAIN(state, kt, x, y, steps=STEPS, batch=BATCH)
    after = SAMPLE(state, ks, N_SAMPLES)
    assert_finite(m)
    assert m["d_loss"].shape == (STEPS,) and int(state.step) == STEPS
    # Measured (600 steps), seeds 0 / 1 / 2: in the disc 0.011 / 0.077 / 0.009 before,
    # 0.985 / 1.000 / 0.961 after; within 0.45 of the centre 1.000 each after; distance of
    # the generated mean to the centre 0.58 / 0.61 / 0.71 before, 0.21 / 0.16 / 0.14 after.
    # Over seeds 0-5, checked every 250 steps up to 2000: in the disc >= 0.91 throughout.
    assert 0.04 < base < 0.11
    assert in_disc(after) > max(0.6, 4 * base, in_disc(before) + 0.5)
    assert in_disc(after, radius=0.45) > 0.85
    d_before = np.linalg.norm(np.asarray(before.mean(0)) - TARGET)
    d_after = np.linalg.norm(np.asarray(after.mean(0)) - TARGET)
    assert d_after < min(RADIUS, 0.6 * d_before)
    # D still ranks positives above negatives (fakes on the disc pull both towards a = -1).
    assert float(m["d_real_pos"][-100:].mean()) > float(m["d_real_neg"][-100:].mean()) + 0.03
    # Not collapsed to a point: a uniform disc of radius 0.3 has a per-axis std of 0.15.
    assert float(jnp.min(after.std(0))) > 0.01


def test_training_is_deterministic():
    kx, ki, kt, _ = jax.random.split(jax.random.PRNGKey(0), 4)
    x, y = toy(kx)
    a, ma = TRAIN(fresh(ki, x), kt, x, y, steps=STEPS, batch=BATCH)
    b, mb = TRAIN(fresh(ki, x), kt, x, y, steps=STEPS, batch=BATCH)
    for u, v in zip(jax.tree.leaves((a, ma)), jax.tree.leaves((b, mb)), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def decoy_data(key):
    """The toy plus N invalid rows labelled positive around (-0.6, -0.6), inside the box."""
    kx, kd = jax.random.split(key)
    x, y = toy(kx)
    decoy = -0.6 + 0.1 * jax.random.normal(kd, (N, 2))
    xs = jnp.concatenate([x, decoy])
    ys = jnp.concatenate([y, jnp.ones((N,), jnp.float32)])
    valid = jnp.concatenate([jnp.ones((N,), bool), jnp.zeros((N,), bool)])
    return xs, ys, valid


def test_invalid_rows_do_not_attract_samples():
    kx, ki, kt, ks = jax.random.split(jax.random.PRNGKey(0), 4)
    xs, ys, valid = decoy_data(kx)
    masked, m = TRAIN(fresh(ki, xs, valid), kt, xs, ys, valid, steps=STEPS, batch=BATCH)
    assert_finite(m)
    s = SAMPLE(masked, ks, N_SAMPLES)
    assert float(m["pos_frac"].mean()) < 0.11  # only the toy's ~7% positives are drawn
    assert in_disc(s) > 0.6
    assert in_disc(s, center=-0.6, radius=0.45) < 0.05
    # The control: the same rows unmasked pull the generator to the decoy.
    unmasked, m = TRAIN(fresh(ki, xs), kt, xs, ys, steps=STEPS, batch=BATCH)
    assert float(m["pos_frac"].mean()) > 0.4
    assert in_disc(SAMPLE(unmasked, ks, N_SAMPLES), center=-0.6, radius=0.45) > 0.5


def test_no_valid_row():
    """No labelled data: only the fake term trains, nothing is NaN, the frame is kept."""
    kx, ki, kt, _ = jax.random.split(jax.random.PRNGKey(3), 4)
    xs, ys, valid = decoy_data(kx)
    none = jnp.zeros_like(valid)
    state = gg.init_gan(ki, 2, hidden=HIDDEN)
    assert np.all(np.asarray(gg.set_scale(state, xs, none).scale) == 1.0)
    state, m = TRAIN(state, kt, xs, ys, none, steps=STEPS, batch=BATCH)
    assert_finite(m)
    assert np.all(np.asarray(m["pos_frac"]) == 0.0)
    assert np.all(np.asarray(m["d_real_pos"]) == 0.0)


# ---- scale --------------------------------------------------------------------------------
def test_large_scale_and_constant_dimension():
    """Dims 0-1 in 300 +- 100 (the disc scaled by 100), dim 2 constant, dim 3 ~ 0.01."""
    kx, k3, ki, kt, ks = jax.random.split(jax.random.PRNGKey(1), 5)
    x2, y = toy(kx)
    x = jnp.concatenate([300.0 + 100.0 * x2, jnp.full((N, 1), 7.0),
                         0.01 * jax.random.uniform(k3, (N, 1), minval=-1.0, maxval=1.0)], 1)
    state = fresh(ki, x, dim=4)
    np.testing.assert_allclose(state.center, [300.0, 300.0, 7.0, 0.0], atol=0.5)
    np.testing.assert_allclose(state.scale, [100.0, 100.0, 1e-3, 0.01], rtol=0.01)
    state, m = TRAIN(state, kt, x, y, steps=STEPS, batch=BATCH)
    assert_finite(m)
    s = np.asarray(SAMPLE(state, ks, N_SAMPLES))
    assert np.all(np.isfinite(s))
    lo, hi = np.asarray(x.min(0)), np.asarray(x.max(0))
    assert np.all(s >= lo - 1e-3) and np.all(s <= hi + 1e-3)  # inside the data's box
    assert np.max(np.abs(s[:, 2] - 7.0)) <= 1.1e-3
    assert in_disc(s[:, :2], center=300.0 + 100.0 * TARGET, radius=100.0 * RADIUS) > 0.6


def test_set_scale_ignores_invalid_rows():
    x = jnp.array([[0.0, 5.0], [2.0, 5.0], [1e6, -1e6]], jnp.float32)
    state = gg.init_gan(jax.random.PRNGKey(0), 2, hidden=(8,))
    out = SET_SCALE(state, x, jnp.array([True, True, False]))
    np.testing.assert_allclose(out.center, [1.0, 5.0])
    np.testing.assert_allclose(out.scale, [1.0, 1e-3])
    assert out.center.dtype == jnp.float32


# ---- labels and band ----------------------------------------------------------------------
def test_label_intermediate():
    s = jnp.array([0.0, 0.5, 1.0, 1.5, 2.0, jnp.nan, -jnp.inf, jnp.inf])
    lab = jax.jit(gg.label_intermediate)(s, 0.5, 1.5)
    assert lab.dtype == jnp.float32
    np.testing.assert_array_equal(lab, [0, 1, 1, 1, 0, 0, 0, 0])


def test_band_from_quantiles():
    s = jnp.arange(11.0)
    lo, hi = BAND(s, jnp.ones((11,), bool), 0.1, 0.9)
    np.testing.assert_allclose([lo, hi], [1.0, 9.0], atol=1e-5)
    # Invalid slots (a buffer's empty ones score -inf) do not move the band.
    s2 = jnp.concatenate([s, jnp.full((5,), -jnp.inf), jnp.full((5,), 1e9)])
    valid = jnp.arange(21) < 11
    lo2, hi2 = BAND(s2, valid, 0.1, 0.9)
    np.testing.assert_allclose([lo2, hi2], [1.0, 9.0], atol=1e-5)
    np.testing.assert_array_equal(gg.label_intermediate(s2, lo2, hi2),
                                  (valid & (s2 >= 1.0) & (s2 <= 9.0)).astype(np.float32))
    # No valid score: NaN band, no positive.
    lo3, hi3 = BAND(s2, jnp.zeros((21,), bool), 0.1, 0.9)
    assert np.isnan(lo3) and np.isnan(hi3)
    assert float(jnp.sum(gg.label_intermediate(s2, lo3, hi3))) == 0.0


# ---- pytree / jit -------------------------------------------------------------------------
def test_state_is_a_jittable_pytree_with_traced_lr():
    kx, ki, kt = jax.random.split(jax.random.PRNGKey(0), 3)
    x, y = toy(kx)
    traces = []

    def counted(state, key):
        traces.append(1)
        return gg.train(state, key, x, y, steps=3, batch=32)

    run = jax.jit(counted)
    a = fresh(ki, x, lr=1e-3)
    b = fresh(ki, x, lr=0.0)  # a separate init_gan call, another learning rate
    assert jax.tree.structure(a) == jax.tree.structure(b)
    a2, ma = run(a, kt)
    b2, _ = run(b, kt)
    assert len(traces) == 1  # one compilation for both: lr is traced, optimiser is static
    assert int(a2.step) == 3 and int(b2.step) == 3
    # lr = 0 leaves the parameters as they were; lr > 0 moves them.
    for u, v in zip(jax.tree.leaves(b.g_params), jax.tree.leaves(b2.g_params), strict=True):
        np.testing.assert_array_equal(u, v)
    assert any(not np.array_equal(u, v) for u, v in
               zip(jax.tree.leaves(a.g_params), jax.tree.leaves(a2.g_params), strict=True))
    assert_finite(ma)
    # One train_step under jit: the documented metrics, all scalars.
    s, m = STEP(a, kt, x, y, batch=32)
    assert {"d_loss", "g_loss", "d_real_pos", "d_fake"} <= set(m)
    assert all(np.shape(v) == () for v in m.values())
    out = SAMPLE(s, kt, 5)
    assert out.shape == (5, 2) and out.dtype == jnp.float32


def test_networks_shapes():
    z = jnp.zeros((7, 4))
    g = gg.Generator((16,), 3)
    u = g.apply(g.init(jax.random.PRNGKey(0), z), z)
    assert u.shape == (7, 3) and np.all(np.abs(np.asarray(u)) < 1.0)
    d = gg.Discriminator((16,))
    assert d.apply(d.init(jax.random.PRNGKey(1), u), u).shape == (7,)
