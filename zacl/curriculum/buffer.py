"""A fixed-capacity, jittable buffer of initial states (paper Alg. 2).

The buffer is a pytree (:class:`StateBuffer`) plus pure functions. Empty slots hold
score ``-inf`` and ``valid = False``. One update is:

1. :func:`rescore` every stored state with the latest ensemble;
2. :func:`insert` the visited states of the last rollout: a candidate enters only if its
   Euclidean distance (on the env's state vector) to every stored state, and to every other
   candidate entering with it, exceeds ``delta``;
3. when the buffer is over capacity, the lowest scores are evicted (inside :func:`insert`).

Batched insertion differs from Alg. 2's one-at-a-time loop in one detail: a candidate is
tested against the buffer as it was before this batch's evictions, so a candidate close to
a state that this very batch evicts is refused. At most ``max_insert`` candidates (drawn at
random among the far-enough ones) enter per call, which keeps shapes static.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class StateBuffer:
    states: object  # env state pytree, every leaf with leading axis K
    vecs: jax.Array  # (K, d) state vectors for the distance test
    scores: jax.Array  # (K,) -inf where empty
    valid: jax.Array  # (K,) bool
    born: jax.Array  # (K,) int32: the iteration at which each state entered

    @property
    def capacity(self) -> int:
        return self.scores.shape[0]

    @property
    def size(self):
        return jnp.sum(self.valid.astype(jnp.int32))


def init_buffer(example_state, vec_dim: int, capacity: int) -> StateBuffer:
    """An empty buffer shaped after one env state (``example_state``)."""
    if capacity < 1:
        raise ValueError(f"buffer capacity must be >= 1, got {capacity}")
    states = jax.tree.map(
        lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example_state
    )
    return StateBuffer(
        states=states,
        vecs=jnp.zeros((capacity, vec_dim), jnp.float32),
        scores=jnp.full((capacity,), -jnp.inf, jnp.float32),
        valid=jnp.zeros((capacity,), bool),
        born=jnp.zeros((capacity,), jnp.int32),
    )


def rescore(buf: StateBuffer, new_scores, mode: str = "latest", alpha: float = 0.5):
    """Replace stored scores by ``new_scores`` (K,), computed with the latest critics.

    ``mode``: ``latest`` (Alg. 2), ``running_average`` (``(1 - alpha) * old + alpha * new``)
    or ``stale`` (keep the insertion-time score). Empty slots stay ``-inf``.
    """
    if mode == "latest":
        s = new_scores
    elif mode == "running_average":
        s = (1 - alpha) * buf.scores + alpha * new_scores
    elif mode == "stale":
        s = buf.scores
    else:
        raise ValueError(f"unknown rescore mode {mode!r}")
    return buf.replace(scores=jnp.where(buf.valid, s, -jnp.inf))


def _sq_dists(a, b):
    """Pairwise squared Euclidean distances (N, d) x (M, d) -> (N, M), clipped at 0."""
    d2 = jnp.sum(a**2, -1)[:, None] + jnp.sum(b**2, -1)[None, :] - 2.0 * a @ b.T
    return jnp.maximum(d2, 0.0)


def _far_in_priority_order(buf: StateBuffer, vecs, ok, u, delta2, c: int):
    """Which candidates are known to pass the distance test (``ok`` and farther than
    ``sqrt(delta2)`` from every stored state), tested in blocks of ``2 c`` in order of
    decreasing priority ``u`` until ``c`` have passed or all were tested.

    Only the ``c`` far candidates of highest priority can enter, so the candidates left
    untested (all of lower priority than ``c`` that passed) never matter: the top ``c`` of
    ``where(far, u, -1)`` are the same as with every candidate tested, ties included
    (``top_k`` orders equal priorities by index here as there). It spares most of the
    (N, capacity) distance matrix: at predator-prey's defaults N = 8000 candidates offer
    256 places, and the first block usually fills them."""
    n = vecs.shape[0]
    k = min(n, 2 * c)
    blocks = -(-n // k)
    _, order = jax.lax.top_k(u, n)  # decreasing priority, equal ones by index
    order = jnp.concatenate([order, jnp.zeros((blocks * k - n,), order.dtype)])

    def more(carry):
        b, passed, _ = carry
        return (b < blocks) & (passed < c)

    def test(carry):
        b, passed, far = carry
        ids = jax.lax.dynamic_slice(order, (b * k,), (k,))
        real = b * k + jnp.arange(k) < n
        d2 = jnp.where(buf.valid[None, :], _sq_dists(vecs[ids], buf.vecs), jnp.inf)
        f = real & ok[ids] & (jnp.min(d2, axis=1) > delta2)
        return b + 1, passed + jnp.sum(f.astype(jnp.int32)), far.at[ids].max(f)

    init = (jnp.int32(0), jnp.int32(0), jnp.zeros((n,), bool))
    return jax.lax.while_loop(more, test, init)[2]


def insert(buf: StateBuffer, key, states, vecs, scores, delta: float, max_insert: int,
           mask=None, now=0):
    """Offer N candidates (``states`` leaves with leading N, ``vecs`` (N, d)).

    ``scores`` is either an (N,) array or a function mapping a batch of candidate states
    (leading axis ``min(max_insert, N)``) to their scores; the function form scores only the
    candidates that passed the distance test, which is much cheaper when N is large.
    ``mask`` (N,) marks the candidates that may be offered at all (e.g. non-terminal ones).
    ``now`` (the iteration) is recorded as the entering states' ``born``.
    Returns ``(new_buffer, n_inserted)`` where ``n_inserted`` counts candidates accepted by
    the distance test (some may be evicted at once if their score is the lowest).
    """
    n = vecs.shape[0]
    c = min(max_insert, n)
    delta2 = jnp.float32(delta) ** 2
    ok = jnp.ones((n,), bool) if mask is None else mask
    # Up to c far-enough candidates, in random order: the c with the highest priority u
    # among those farther than delta from every stored state.
    u = jax.random.uniform(key, (n,))
    far = _far_in_priority_order(buf, vecs, ok, u, delta2, c)
    prio = jnp.where(far, u, -1.0)
    top_p, idx = jax.lax.top_k(prio, c)
    chosen = top_p >= 0.0
    cv = vecs[idx]
    dc = _sq_dists(cv, cv)

    def greedy(accepted, i):
        clash = jnp.any(accepted & (dc[i] <= delta2))
        acc_i = chosen[i] & ~clash
        return accepted.at[i].set(acc_i), None

    accepted, _ = jax.lax.scan(greedy, jnp.zeros((c,), bool), jnp.arange(c))
    # Pool the stored states with the accepted ones; keep the K best scores.
    chosen_states = jax.tree.map(lambda x: x[idx], states)
    cand_scores = scores(chosen_states) if callable(scores) else scores[idx]
    new_scores = jnp.where(accepted, cand_scores, -jnp.inf)
    pool_scores = jnp.concatenate([buf.scores, new_scores])
    pool_valid = jnp.concatenate([buf.valid, accepted])
    # Valid entries always beat empty ones, whatever their score.
    rank_key = jnp.where(pool_valid, pool_scores, -jnp.inf)
    rank_key = jnp.where(pool_valid & jnp.isneginf(pool_scores), jnp.finfo(jnp.float32).min,
                         rank_key)
    _, keep = jax.lax.top_k(rank_key, buf.capacity)
    pool_states = jax.tree.map(lambda s, x: jnp.concatenate([s, x]), buf.states, chosen_states)
    born = jnp.concatenate([buf.born, jnp.full((c,), now, jnp.int32)])
    new_buf = StateBuffer(
        states=jax.tree.map(lambda x: x[keep], pool_states),
        vecs=jnp.concatenate([buf.vecs, cv])[keep],
        scores=pool_scores[keep],
        valid=pool_valid[keep],
        born=born[keep],
    )
    new_buf = new_buf.replace(scores=jnp.where(new_buf.valid, new_buf.scores, -jnp.inf))
    return new_buf, jnp.sum(accepted.astype(jnp.int32))


def sample_weights(buf: StateBuffer, floor: float = 1e-8):
    """The (unnormalised) sampling weight of every slot: ``max(score, 0) + floor`` where
    valid, 0 where empty."""
    return jnp.where(buf.valid, jnp.maximum(buf.scores, 0.0) + floor, 0.0)


def diagnostics(buf: StateBuffer, now, floor: float = 1e-8, ref_vecs=None, ref_vecs2=None):
    """What shows the buffer at work (all scalars):

    - ``fill``: share of the capacity in use;
    - ``ess``: effective sample size of the sampling weights, ``(sum w)^2 / sum w^2``, and
      ``ess_frac``, the same over the number of stored states (1 = uniform sampling);
    - ``age_stored``: mean iterations since insertion of the stored states, and
      ``age_sampled``: the same under the sampling distribution;
    - with ``ref_vecs`` and ``ref_vecs2`` (two independent draws of default-start state
      vectors): ``rho0_dist``, the mean distance from a stored state to its nearest
      ``ref_vecs`` draw over the same for a ``ref_vecs2`` draw. About 1 while the buffer holds
      states like rho_0's, larger as it moves away.
    """
    w = sample_weights(buf, floor)
    size = jnp.sum(buf.valid.astype(jnp.float32))
    n = jnp.maximum(size, 1.0)
    ess = jnp.sum(w) ** 2 / jnp.maximum(jnp.sum(w**2), 1e-30)
    age = (jnp.asarray(now, jnp.int32) - buf.born).astype(jnp.float32)
    out = {
        "fill": size / buf.capacity,
        "ess": ess,
        "ess_frac": ess / n,
        "age_stored": jnp.sum(jnp.where(buf.valid, age, 0.0)) / n,
        "age_sampled": jnp.sum(w * age) / jnp.maximum(jnp.sum(w), 1e-30),
    }
    if ref_vecs is not None:
        near = jnp.sqrt(jnp.min(_sq_dists(buf.vecs, ref_vecs), axis=1))
        ref = jnp.mean(jnp.sqrt(jnp.min(_sq_dists(ref_vecs2, ref_vecs), axis=1)))
        out["rho0_dist"] = (jnp.sum(jnp.where(buf.valid, near, 0.0)) / n
                            / jnp.maximum(ref, 1e-12))
    return out


def sample_indices(buf: StateBuffer, key, n: int, floor: float = 1e-8):
    """``n`` indices drawn with probability proportional to ``score + floor`` over valid slots.

    Inverse-CDF sampling (one uniform per draw). With an empty buffer the result is
    meaningless; callers check ``buf.size > 0``.
    """
    cdf = jnp.cumsum(sample_weights(buf, floor))
    u = jax.random.uniform(key, (n,)) * cdf[-1]
    idx = jnp.searchsorted(cdf, u, side="right")
    return jnp.minimum(idx, buf.capacity - 1)
