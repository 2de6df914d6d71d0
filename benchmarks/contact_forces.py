"""The optimisation barriers in the envs' physics, with and without: same results, speed.

    python benchmarks/contact_forces.py [--env predator-prey] [--batch 4096] [--rounds 2]
    python benchmarks/contact_forces.py --env hide-and-seek --batch 1024

Steps once from many states along random rollouts both ways and says whether states and
rewards are bit-identical (else the largest difference), then prints raw env steps/s at
``--batch`` both ways, alternating in one process (the jit cache is keyed on the traced
function, so each way compiles its own). Why the barriers (docs/design.md, "Python 3.12
and jax 0.12"): jax 0.12's XLA:CPU fuses an expensive shared value into the loop fusions
that use it, and a loop fusion recomputes it once per output element:

- predator-prey (``CONTACT_BARRIER``): the per-agent contact-force sums, fused into the
  stack that assembles the force array;
- hide-and-seek (``TRIG_BARRIER``): the objects' cos and sin in the contact solver, fused
  into the pair terms.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

from zacl.bench import env_steps_per_second
from zacl.envs import make
from zacl.envs import predator_prey as pp
from zacl.envs.hide_and_seek import env as hns

#: env -> (module, name of its barrier switch, rollout states, rollout steps)
BARRIERS = {"predator-prey": (pp, "CONTACT_BARRIER", 256, 50),
            "hide-and-seek": (hns, "TRIG_BARRIER", 128, 40)}


def _switch(name: str, on: bool) -> None:
    mod, flag = BARRIERS[name][:2]
    setattr(mod, flag, on)


def _states(name: str):
    env = make(name)
    n, steps = BARRIERS[name][2:]
    key = jax.random.PRNGKey(3)

    def body(s, k):
        ks = jax.random.split(k, s.t.shape[0])
        s2 = jax.vmap(env.step_env)(ks, s, jax.vmap(env.random_actions)(ks))[0]
        return s2, s2  # within the horizon: no resets needed

    s0 = jax.vmap(env.sample_initial_state)(jax.random.split(key, n))
    states = jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(key, steps)))(s0)[1]
    states = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), states)
    keys = jax.random.split(jax.random.PRNGKey(9), states.t.shape[0])
    return keys, states, jax.vmap(env.random_actions)(keys)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="predator-prey", choices=sorted(BARRIERS))
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args(argv)
    keys, states, actions = _states(a.env)
    outs = {}
    for on in (True, False):
        _switch(a.env, on)
        env = make(a.env)  # a new env: its step is traced anew
        outs[on] = jax.jit(jax.vmap(env.step_env))(keys, states, actions)[:2]
    pairs = list(zip(jax.tree.leaves(outs[True]), jax.tree.leaves(outs[False]), strict=True))
    same = all(bool(jnp.array_equal(x, y)) for x, y in pairs)
    worst = max(float(jnp.max(jnp.abs(x.astype(jnp.float32) - y.astype(jnp.float32))))
                for x, y in pairs)
    print(f"{a.env}, jax {jax.__version__}: one step from {states.t.shape[0]:,} states, with "
          "and without the barrier: " + ("bit-identical" if same else
                                         f"DIFFERENT (largest difference {worst:.2g})"))
    speed = {True: [], False: []}
    for _ in range(a.rounds):
        for on in (False, True):
            _switch(a.env, on)
            speed[on].append(env_steps_per_second(make(a.env), a.batch))
    _switch(a.env, True)
    for on in (False, True):
        print(f"  {'with' if on else 'without'} the barrier: batch {a.batch}: "
              + ", ".join(f"{x / 1e6:.3f}M" for x in speed[on]) + " env steps/s")
    print(f"  ratio (best of each): {max(speed[True]) / max(speed[False]):.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
