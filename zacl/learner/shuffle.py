"""Random permutations for PPO's minibatches without a sort.

``jax.random.permutation(key, n)`` shuffles by sorting random keys, twice for n of a few
thousand (its collision rule), and XLA:CPU's sort calls its comparator per comparison:
drawing the ``m + 1`` permutations of 8000 samples of one predator-prey epoch took 20 ms,
about a tenth of a ZACL update, for work that does not depend on the data.

:func:`feistel_permutation` computes the permutation elementwise instead. Each index
``i < n`` is encrypted with a balanced Feistel network over ``2b`` bits (``4^b >= n``), whose
round function is an integer hash of the half and a round key drawn from ``key``; an
output ``>= n`` is encrypted again until it falls below ``n`` (cycle walking). A Feistel
network is a bijection of ``[0, 4^b)`` whatever its round function, and cycle walking
restricts a bijection to a bijection of ``[0, n)``, so the result is always a permutation;
with pseudo-random round functions, four rounds already make it indistinguishable from a
random one (Luby and Rackoff, 1988). Six rounds are used. Each element walks at most a few
times on average (``4^b < 4n``), in one ``lax.while_loop`` over the whole vector.

It is meant for thousands of samples. On tiny domains it is not uniform: a Feistel network
only makes even permutations of its domain (at ``n = 16`` every draw is even), and with
``n = 6`` the ordered pairs of the first two positions are visibly uneven. At ``n = 8000``
``tests/test_shuffle.py`` finds the statistics of a random permutation. Drawing the four
permutations of a predator-prey epoch (4 x 8000) took 2.3 ms against 20-21 ms for
``jax.random.permutation`` (one process, both cores busy with other runs).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

ROUNDS = 6
_M1, _M2 = 0x9E3779B1, 0x85EBCA77  # odd multipliers (golden ratio, murmur3's finaliser)


def _half_bits(n: int) -> int:
    """Bits per Feistel half: the least b with 4^b >= n (at least 1)."""
    b = 1
    while 4 ** b < n:
        b += 1
    return b


def _round(x, k):
    """The round function: a 32-bit integer hash of the half ``x`` and round key ``k``."""
    x = (x ^ k) * jnp.uint32(_M1)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(_M2)
    return x ^ (x >> 13)


def feistel_permutation(key, n: int):
    """A pseudo-random permutation of ``0 .. n-1`` (int32, shape (n,)) drawn from ``key``;
    see the module docstring. ``n`` is static."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    b = _half_bits(n)
    mask = jnp.uint32((1 << b) - 1)
    keys = jax.random.bits(key, (ROUNDS,), jnp.uint32)

    def encrypt(x):
        left, right = x >> b, x & mask
        for r in range(ROUNDS):
            left, right = right, left ^ (_round(right, keys[r]) & mask)
        return (left << b) | right

    y = encrypt(jnp.arange(n, dtype=jnp.uint32))
    y = jax.lax.while_loop(lambda y: jnp.any(y >= n),
                           lambda y: jnp.where(y >= n, encrypt(y), y), y)
    return y.astype(jnp.int32)


def permutation(kind: str, key, n: int):
    """A random permutation of ``0 .. n-1``: ``"sort"`` is ``jax.random.permutation`` (what
    zacl always drew), ``"feistel"`` is :func:`feistel_permutation`."""
    if kind == "feistel":
        return feistel_permutation(key, n)
    return jax.random.permutation(key, n)


__all__ = ["ROUNDS", "feistel_permutation", "permutation"]
