"""Predator-prey's contact forces with and without the optimisation barrier in ``step_env``.

    python benchmarks/contact_forces.py [--batch 4096] [--rounds 2]

Checks that one step from 12,800 states along random rollouts gives bit-identical states
and rewards both ways, and prints raw env steps/s at ``--batch`` both ways, alternating in
one process (the jit cache is keyed on the traced function, so each way compiles its own).
Why: on jax 0.12 XLA:CPU fuses the per-agent force sums into the stack that assembles the
force array and recomputes every pair's contact term once per output element; the barrier
keeps the sums as their own buffers (docs/design.md, "Python 3.12 and jax 0.12").
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

from zacl.bench import env_steps_per_second
from zacl.envs import make
from zacl.envs import predator_prey as pp


def _one_step(barrier: bool, keys, states, actions):
    pp.CONTACT_BARRIER = barrier
    env = make("predator-prey")  # a new env: its step is traced anew
    out = jax.jit(jax.vmap(env.step_env))(keys, states, actions)
    return env, out[:2]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args(argv)
    env = make("predator-prey")
    key = jax.random.PRNGKey(3)

    def body(s, k):
        ks = jax.random.split(k, s.t.shape[0])
        acts = jax.vmap(env.random_actions)(ks)
        s2 = jax.vmap(env.step_env)(ks, s, acts)[0]  # 50 steps: within the horizon
        return s2, s2

    s0 = jax.vmap(env.sample_initial_state)(jax.random.split(key, 256))
    states = jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(key, 50)))(s0)[1]
    states = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), states)
    keys = jax.random.split(jax.random.PRNGKey(9), states.t.shape[0])
    actions = jax.vmap(env.random_actions)(keys)
    envs = {}
    outs = {}
    for barrier in (True, False):
        envs[barrier], outs[barrier] = _one_step(barrier, keys, states, actions)
    same = all(bool(jnp.array_equal(x, y)) for x, y in
               zip(jax.tree.leaves(outs[True]), jax.tree.leaves(outs[False]), strict=True))
    print(f"jax {jax.__version__}: one step from {states.t.shape[0]:,} states, with and "
          f"without the barrier: {'bit-identical' if same else 'DIFFERENT'}")
    speed = {True: [], False: []}
    for _ in range(a.rounds):
        for barrier in (False, True):
            pp.CONTACT_BARRIER = barrier
            speed[barrier].append(env_steps_per_second(make("predator-prey"), a.batch))
    pp.CONTACT_BARRIER = True
    for barrier in (False, True):
        print(f"  {'with' if barrier else 'without'} the barrier: batch {a.batch}: "
              + ", ".join(f"{x / 1e6:.2f}M" for x in speed[barrier]) + " env steps/s")
    print(f"  ratio (best of each): {max(speed[True]) / max(speed[False]):.2f}x")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
