"""A GoalGAN-style generator of episode start states (the ``goalgan`` ablation).

After Florensa et al. 2018, "Automatic Goal Generation for Reinforcement Learning Agents"
(ICML). There, goals whose success rate lies in an intermediate band [R_min, R_max] are
labelled positive, and a least-squares GAN (LSGAN, their Eq. 5-6, with a = -1, b = 1, c = 0)
learns to generate goals the discriminator scores as positive:

- discriminator: ``E_labelled[y (D(x) - b)^2 + (1 - y) (D(x) - a)^2] + E_z[(D(G(z)) - a)^2]``;
- generator: ``E_z[(D(G(z)) - c)^2]``.

Here the "goals" are env state vectors ``x`` (N, D) and the label says whether a state's
score (the critic ensemble's value disagreement) lies in a band; the generator proposes
episode *start states* (mapping a vector back to a valid env state happens elsewhere).

The networks work in normalised coordinates: the state keeps a per-dimension ``center`` and
``scale``, the midpoint and (floored) half-width of the valid data's bounding box
(:func:`set_scale`). The discriminator sees ``(x - center) / scale``, and the generator ends
in ``tanh``: its output ``u`` in (-1, 1)^D stands for ``center + scale * u``. So generated
states are on the data's scale whatever its units, and never leave the box of the states it
was fitted on (which, for start states, is the region of states known to be reachable; with
a linear output, a 40-D toy run put generated values at 3-5x the data's range in the
dimensions that did not matter to the label). Refitting the frame (say every curriculum
iteration) keeps the networks, which then read their coordinates in the new box.

Everything is pure and jittable with static sizes. The two Adam optimisers are one
module-level transformation (:data:`ADAM`) whose learning rate lives in the optimiser state
(``optax.inject_hyperparams``), so the learning rate is traced (a sweep is one more vmap)
and states built by separate :func:`init_gan` calls of equal sizes share one compilation.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from zacl.networks.mlp import MLP

# LSGAN targets (GoalGAN Eq. 5-6): D -> B on positives, D -> A on negatives and fakes; the
# generator pulls D(G(z)) to C, the decision boundary's middle.
A, B, C = -1.0, 1.0, 0.0

# Adam with beta1 = 0.5, the usual GAN setting (DCGAN; LSGAN, Mao et al. 2017): with the
# default 0.9 the toy test's generator hops between modes much more.
ADAM = optax.inject_hyperparams(optax.adam)(learning_rate=1e-3, b1=0.5)


class Generator(nn.Module):
    """Noise (..., noise_dim) -> a state in normalised coordinates (..., out), in (-1, 1)."""

    hidden: Sequence[int] = (128, 128)
    out: int = 1

    @nn.compact
    def __call__(self, z):
        return jnp.tanh(MLP(tuple(self.hidden), self.out)(z))


class Discriminator(nn.Module):
    """A state in normalised coordinates (..., D) -> its LSGAN score (...)."""

    hidden: Sequence[int] = (128, 128)

    @nn.compact
    def __call__(self, x):
        return MLP(tuple(self.hidden), 1)(x)[..., 0]


@struct.dataclass
class GANState:
    """Generator and discriminator parameters, their Adam states (learning rate inside,
    traced), the data frame and a step counter. The net sizes are static fields, so the
    state goes through ``jax.jit`` and ``lax.scan`` as is."""

    g_params: object
    d_params: object
    g_opt: optax.OptState
    d_opt: optax.OptState
    center: jax.Array  # (D,) data frame: x = center + scale * u
    scale: jax.Array  # (D,)
    step: jax.Array  # () int32, train steps so far
    noise_dim: int = struct.field(pytree_node=False, default=4)
    hidden: tuple = struct.field(pytree_node=False, default=(128, 128))

    @property
    def dim(self) -> int:
        return self.center.shape[-1]

    @property
    def generator(self) -> Generator:
        return Generator(self.hidden, self.dim)

    @property
    def discriminator(self) -> Discriminator:
        return Discriminator(self.hidden)


def init_gan(key, dim: int, noise_dim: int = 4, hidden: Sequence[int] = (128, 128),
             lr: float = 1e-3) -> GANState:
    """Fresh networks for D-dimensional states, with ``center = 0`` and ``scale = 1``
    (call :func:`set_scale` on the data before training)."""
    hidden = tuple(int(h) for h in hidden)
    kg, kd = jax.random.split(key)
    g_params = Generator(hidden, dim).init(kg, jnp.zeros((1, noise_dim), jnp.float32))
    d_params = Discriminator(hidden).init(kd, jnp.zeros((1, dim), jnp.float32))

    def opt(params):
        s = ADAM.init(params)
        s.hyperparams["learning_rate"] = jnp.asarray(lr, jnp.float32)
        return s

    return GANState(
        g_params=g_params, d_params=d_params, g_opt=opt(g_params), d_opt=opt(d_params),
        center=jnp.zeros((dim,), jnp.float32), scale=jnp.ones((dim,), jnp.float32),
        step=jnp.zeros((), jnp.int32), noise_dim=int(noise_dim), hidden=hidden,
    )


def _row_weights(x, valid):
    return (jnp.ones(x.shape[:1], jnp.float32) if valid is None
            else jnp.asarray(valid).astype(jnp.float32))


def set_scale(state: GANState, x, valid=None, min_scale: float = 1e-3) -> GANState:
    """Fit the frame to the valid rows of ``x`` (N, D): ``center`` the midpoint of their
    bounding box, ``scale`` its half-width floored at ``min_scale``, so that a constant
    dimension maps to 0 (and its generated values stay within ``min_scale`` of the
    constant) rather than dividing by zero. With no valid row the old frame is kept."""
    x = jnp.asarray(x, jnp.float32)
    ok = (jnp.ones(x.shape[:1], bool) if valid is None else jnp.asarray(valid, bool))[:, None]
    lo = jnp.min(jnp.where(ok, x, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(ok, x, -jnp.inf), axis=0)
    any_ok = jnp.any(ok)
    center = jnp.where(any_ok, 0.5 * (lo + hi), state.center)
    scale = jnp.where(any_ok, jnp.maximum(0.5 * (hi - lo), min_scale), state.scale)
    return state.replace(center=center, scale=scale)


def label_intermediate(scores, lo, hi):
    """GoalGAN's label: 1.0 where ``lo <= score <= hi``, else 0.0 (float32)."""
    s = jnp.asarray(scores)
    return ((s >= lo) & (s <= hi)).astype(jnp.float32)


def band_from_quantiles(scores, valid, q_lo: float, q_hi: float):
    """``(lo, hi)``: the ``q_lo`` and ``q_hi`` quantiles of the valid scores.

    GoalGAN's band [R_min, R_max] is on success rates, which have a fixed meaningful range
    (0.1-0.9 in the paper: neither solved nor hopeless). A value-disagreement score has no
    fixed range (it scales with the squared return and shrinks as the critics agree), so the
    analogue is a band relative to the current score distribution: e.g. ``q_lo = 0.5``,
    ``q_hi = 0.95`` labels the upper half of the states positive while dropping the top
    tail, where a few outliers of disagreement sit. With no valid score both are NaN and
    :func:`label_intermediate` labels everything 0.
    """
    s = jnp.where(jnp.asarray(valid, bool), jnp.asarray(scores, jnp.float32), jnp.nan)
    q = jnp.nanquantile(s, jnp.asarray([q_lo, q_hi], jnp.float32))
    return q[0], q[1]


def _generate(state: GANState, g_params, key, n: int):
    """``n`` states in normalised coordinates from standard normal noise (n, noise_dim)."""
    z = jax.random.normal(key, (n, state.noise_dim), jnp.float32)
    return state.generator.apply(g_params, z)  # normalised coordinates


def sample(state: GANState, key, n: int):
    """``n`` generated states (n, D) in data coordinates."""
    return state.center + state.scale * _generate(state, state.g_params, key, n)


def _masked_mean(v, w):
    return jnp.sum(w * v) / jnp.maximum(jnp.sum(w), 1.0)


def train_step(state: GANState, key, x, labels, valid=None, batch: int = 256):
    """One discriminator then one generator update.

    The discriminator sees ``batch`` labelled rows drawn uniformly with replacement among
    the valid rows of ``x`` (N, D) / ``labels`` (N,) and ``batch`` generated states; the
    generator then a fresh ``batch`` of noise, scored by the updated discriminator. With no
    valid row the labelled term is zero. Returns ``(state, metrics)``, metrics: ``d_loss``,
    ``g_loss``, ``d_real_pos`` / ``d_real_neg`` (mean D on the minibatch's positives /
    negatives; 0 when there are none), ``d_fake`` (mean D on the generated states),
    ``pos_frac`` (share of positives in the minibatch).
    """
    x = jnp.asarray(x, jnp.float32)
    y = jnp.asarray(labels, jnp.float32)
    w = _row_weights(x, valid)
    k_idx, k_fake, k_gen = jax.random.split(key, 3)
    # Inverse-CDF draw among the valid rows (as in buffer.sample_indices).
    cdf = jnp.cumsum(w)
    u = jax.random.uniform(k_idx, (batch,)) * cdf[-1]
    idx = jnp.minimum(jnp.searchsorted(cdf, u, side="right"), x.shape[0] - 1)
    xb = (x[idx] - state.center) / state.scale
    yb, wb = y[idx], w[idx]  # wb = 0 for every row only when no row is valid
    fake = jax.lax.stop_gradient(_generate(state, state.g_params, k_fake, batch))
    disc = state.discriminator

    def d_loss_fn(d_params):
        dr = disc.apply(d_params, xb)
        df = disc.apply(d_params, fake)
        real = yb * (dr - B) ** 2 + (1.0 - yb) * (dr - A) ** 2
        loss = _masked_mean(real, wb) + jnp.mean((df - A) ** 2)
        return loss, (dr, df)

    (d_loss, (dr, df)), d_grads = jax.value_and_grad(d_loss_fn, has_aux=True)(state.d_params)
    d_upd, d_opt = ADAM.update(d_grads, state.d_opt, state.d_params)
    d_params = optax.apply_updates(state.d_params, d_upd)

    def g_loss_fn(g_params):
        dg = disc.apply(d_params, _generate(state, g_params, k_gen, batch))
        return jnp.mean((dg - C) ** 2)

    g_loss, g_grads = jax.value_and_grad(g_loss_fn)(state.g_params)
    g_upd, g_opt = ADAM.update(g_grads, state.g_opt, state.g_params)
    g_params = optax.apply_updates(state.g_params, g_upd)

    metrics = {
        "d_loss": d_loss,
        "g_loss": g_loss,
        "d_real_pos": _masked_mean(dr, wb * yb),
        "d_real_neg": _masked_mean(dr, wb * (1.0 - yb)),
        "d_fake": jnp.mean(df),
        "pos_frac": _masked_mean(yb, wb),
    }
    new = state.replace(g_params=g_params, d_params=d_params, g_opt=g_opt, d_opt=d_opt,
                        step=state.step + 1)
    return new, metrics


def train(state: GANState, key, x, labels, valid=None, steps: int = 100, batch: int = 256):
    """``steps`` :func:`train_step` calls in one ``lax.scan``; metrics stacked (steps,)."""

    def body(s, k):
        return train_step(s, k, x, labels, valid, batch)

    return jax.lax.scan(body, state, jax.random.split(key, steps))
