"""Running value normaliser (MAPPO's ValueNorm: debiased exponential moving moments)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class ValueNorm:
    mean: jnp.ndarray
    mean_sq: jnp.ndarray
    debias: jnp.ndarray

    @classmethod
    def create(cls):
        z = jnp.zeros((), jnp.float32)
        return cls(z, z, z)

    def stats(self, eps: float = 1e-5):
        d = jnp.maximum(self.debias, eps)
        mean = self.mean / d
        var = jnp.maximum(self.mean_sq / d - mean**2, 1e-2)
        return mean, jnp.sqrt(var)

    def update(self, x, beta: float = 0.99999, axis: str | None = None):
        """Fold a batch of returns into the moments (one batch counts as one update).
        ``axis``: the batch is split over this mesh axis (equal parts): the moments are
        those of the whole batch."""
        m, m2 = jnp.mean(x), jnp.mean(x**2)
        if axis is not None:
            m, m2 = jax.lax.pmean((m, m2), axis)
        return ValueNorm(
            beta * self.mean + (1 - beta) * m,
            beta * self.mean_sq + (1 - beta) * m2,
            beta * self.debias + (1 - beta),
        )

    def normalize(self, x):
        mean, std = self.stats()
        return (x - mean) / std

    def denormalize(self, x):
        mean, std = self.stats()
        return x * std + mean
