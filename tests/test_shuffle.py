"""The sort-free minibatch permutation (zacl/learner/shuffle.py): always a permutation, and
at minibatch sizes as uniform as a random one by the statistics a minibatch sampler needs."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from zacl.learner.shuffle import feistel_permutation, permutation


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 17, 1000, 8000, 10240, 12345])
def test_every_draw_is_a_permutation(n):
    keys = jax.random.split(jax.random.PRNGKey(n), 4)
    perms = np.asarray(jax.jit(jax.vmap(lambda k: feistel_permutation(k, n)))(keys))
    assert perms.dtype == np.int32 and perms.shape == (4, n)
    for p in perms:
        assert np.array_equal(np.sort(p), np.arange(n))
    if n > 3:
        assert len({tuple(p) for p in perms}) == 4  # other keys, other permutations


def test_at_minibatch_sizes_it_samples_like_a_random_permutation():
    """n = 8000 (a predator-prey update), over many keys: where an element lands is
    uniform (chi-square over 8 bins), the images of neighbouring indices are as correlated
    as in a random permutation (-1/(n-1)), and a minibatch of the first 2000 has the mean
    index and spread of a uniform sample without replacement, with no arithmetic
    structure between neighbours. (At tiny n the cipher's domain is too small to be
    uniform: the module docstring says so; it is meant for thousands of samples.)"""
    n, draws = 8000, 4000
    perms = np.asarray(jax.jit(jax.vmap(lambda k: feistel_permutation(k, n)))(
        jax.random.split(jax.random.PRNGKey(0), draws)))
    where0 = np.argmax(perms == 0, axis=1)  # where element 0 landed
    counts = np.bincount(where0 * 8 // n, minlength=8)
    chi2 = ((counts - draws / 8) ** 2 / (draws / 8)).sum()
    assert chi2 < 24.3  # 7 degrees of freedom: p ~ 0.001
    for i in (0, 1, 4000):
        r = np.corrcoef(perms[:, i], perms[:, i + 1])[0, 1]
        assert abs(r + 1 / (n - 1)) < 4 / np.sqrt(draws), (i, r)
    mb = perms[:, :2000]
    means = mb.mean(axis=1)
    # sampling 2000 of 8000 without replacement: sd of the mean = sqrt(var * (N-n)/(N-1) / n)
    sd = np.sqrt((n ** 2 - 1) / 12 * 6000 / 7999 / 2000)
    assert abs(means.mean() - 3999.5) < 4 * sd / np.sqrt(draws)
    assert 0.9 < means.std() / sd < 1.1
    gaps = np.abs(np.diff(mb, axis=1))  # E|U - V| = n / 3 for independent uniforms
    assert abs(gaps.mean() / (n / 3) - 1) < 0.01


def test_sort_is_jax_permutation():
    key = jax.random.PRNGKey(5)
    assert np.array_equal(permutation("sort", key, 100), jax.random.permutation(key, 100))
    with pytest.raises(ValueError):
        feistel_permutation(key, 0)
