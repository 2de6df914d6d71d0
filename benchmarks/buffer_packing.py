"""How well does a game's state vector fill ZACL's buffer at the distance threshold delta?

The buffer (``zacl/curriculum/buffer.py``) admits a state only if its Euclidean distance on
``env.state_vector`` to every stored state exceeds ``delta``. How many states that allows
depends on the vector's scale: the greedy packing of a sample of states at ``delta`` (go
through them in random order, keep one if it is farther than ``delta`` from every kept
one) is how many of those states a buffer of unlimited capacity offered them one at a
time in that order would hold, an estimate of how many it can hold at once. It reports, for
draws from rho_0 (``sample_initial_state``), for random-policy visited states (every step
of ``horizon``-long rollouts of uniformly random actions from rho_0, ``env.step_env`` in
jax, vmapped) and, where the env has one, for ``easy_initial_state`` draws (the easy prior
of ``--set prior_states``):

- the median pairwise distance (on up to ``--median-sample`` states);
- the greedy packing size at ``delta`` (stopped once it exceeds ``--cap``, 3 K by default);
- for visited states, the distance between consecutive states of an episode;
- each kind of component's share of the mean squared pairwise distance (positions,
  velocities, angles, ...), so a component that dominates shows up.

Usage::

    python benchmarks/buffer_packing.py [--env hide-and-seek] [--rho0 20000] [--visited 20000]
        [--delta 2.0] [--capacity 10000] [--easy 200] [--set k=v,k=v]

``--set`` passes env parameters; ``--set state_features=positions,state_scale=1.0``
measures zacl 0.1's hide-and-seek vector (agent, object and door positions in metres).
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from zacl.config import _parse_env_value
from zacl.envs import make


def _parse(spec: str) -> dict:
    """``k=v,k=v`` env parameters, each value read as ``--set env.k=v`` reads it."""
    return {k: _parse_env_value(v) for k, v in
            (item.split("=", 1) for item in filter(None, spec.split(",")))}


def rho0_states(env, n: int, key):
    return jax.jit(jax.vmap(env.sample_initial_state))(jax.random.split(key, n))


def visited_states(env, rollouts: int, key, steps: int | None = None):
    """States after every step of ``rollouts`` random-action episodes from rho_0, flattened
    to a leading axis of ``rollouts * steps`` (``steps`` defaults to the horizon)."""
    steps = env.horizon if steps is None else steps

    def one(k):
        k0, kr = jax.random.split(k)
        s0 = env.sample_initial_state(k0)

        def body(s, kk):
            ka, ks = jax.random.split(kk)
            nxt = env.step_env(ks, s, env.random_actions(ka))[0]
            return nxt, nxt

        _, traj = jax.lax.scan(body, s0, jax.random.split(kr, steps))
        return traj

    traj = jax.jit(jax.vmap(one))(jax.random.split(key, rollouts))
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), traj)


def easy_states(env, n: int, key):
    return jax.jit(jax.vmap(env.easy_initial_state))(jax.random.split(key, n))


def vectors(vec_fn, states) -> np.ndarray:
    return np.asarray(jax.jit(jax.vmap(vec_fn))(states), np.float32)


def median_pairwise(v: np.ndarray, sample: int = 2000, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    if len(v) > sample:
        v = v[rng.choice(len(v), sample, replace=False)]
    d2 = _sq_dists(v, v)
    iu = np.triu_indices(len(v), 1)
    return float(np.median(np.sqrt(d2[iu])))


def _sq_dists(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a.astype(np.float64)
    b = b.astype(np.float64)
    d2 = np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None, :] - 2.0 * a @ b.T
    return np.maximum(d2, 0.0)


def greedy_packing(v: np.ndarray, delta: float, cap: int | None = None, seed: int = 0,
                   chunk: int = 1024) -> tuple[int, bool]:
    """Size of the greedy packing of the rows of ``v`` at ``delta`` in a random order: a row is
    kept if its distance to every kept row exceeds ``delta`` (the buffer's test, strict).
    Chunked: each chunk is tested against the rows kept so far in one matrix product, then
    greedily among its own survivors, which is the same as going row by row. Returns
    ``(size, stopped)``; ``stopped`` is True if the packing passed ``cap`` and the scan
    stopped early."""
    rng = np.random.default_rng(seed)
    v = v[rng.permutation(len(v))].astype(np.float64)
    d2max = float(delta) ** 2
    kept = np.zeros((0, v.shape[1]), np.float64)
    for lo in range(0, len(v), chunk):
        c = v[lo:lo + chunk]
        if len(kept):
            far = np.min(_sq_dists(c, kept), axis=1) > d2max
            c = c[far]
        if not len(c):
            continue
        dc = _sq_dists(c, c) <= d2max
        acc = np.zeros(len(c), bool)
        for i in range(len(c)):
            if not np.any(acc & dc[i]):
                acc[i] = True
        kept = np.concatenate([kept, c[acc]])
        if cap is not None and len(kept) > cap:
            return len(kept), True
    return len(kept), False


def _group(name: str) -> str:
    """``agent0_vx`` -> ``agent vel``: the component kind of a ``state_vector_names`` entry."""
    head, _, tail = name.partition("_")
    entity = head.rstrip("0123456789")
    kind = {"x": "pos", "y": "pos", "vx": "vel", "vy": "vel", "cos": "angle", "sin": "angle"}
    return f"{entity} {kind.get(tail, tail)}" if tail else entity


def shares(v: np.ndarray, names) -> str:
    """Each component kind's share of the mean squared pairwise distance (which is twice the
    summed per-component variance), largest first."""
    var = np.var(v.astype(np.float64), axis=0)
    groups = [_group(n) for n in names] if names else [f"c{i}" for i in range(v.shape[1])]
    tot = {}
    for g, x in zip(groups, var, strict=True):
        tot[g] = tot.get(g, 0.0) + x
    total = max(sum(tot.values()), 1e-30)
    items = sorted(tot.items(), key=lambda kv: -kv[1])
    return ", ".join(f"{g} {100 * x / total:.0f}%" for g, x in items)


def report(label: str, v: np.ndarray, delta: float, cap: int, median_sample: int,
           names=None):
    t0 = time.perf_counter()
    med = median_pairwise(v, median_sample)
    size, stopped = greedy_packing(v, delta, cap)
    more = "+ (stopped at the cap)" if stopped else ""
    print(f"{label:>9s}: {len(v):6d} states, median pairwise distance {med:.2f}, greedy "
          f"packing at delta {delta:g}: {size}{more} ({time.perf_counter() - t0:.1f} s)")
    print(f"{'':>11s}share of the squared distance: {shares(v, names)}")
    return med, size, stopped


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="hide-and-seek")
    ap.add_argument("--set", default="", help="env parameters k=v,k=v")
    ap.add_argument("--rho0", type=int, default=20000, help="rho_0 draws")
    ap.add_argument("--visited", type=int, default=20000,
                    help="visited states (rounded up to whole random-action episodes)")
    ap.add_argument("--easy", type=int, default=200, help="easy_initial_state draws (0: none)")
    ap.add_argument("--delta", type=float, default=None, help="default: the env's config")
    ap.add_argument("--capacity", type=int, default=None, help="default: the env's config")
    ap.add_argument("--cap", type=int, default=None, help="stop a packing past this (3 K)")
    ap.add_argument("--median-sample", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    env = make(args.env, **_parse(args.set))
    delta = args.delta if args.delta is not None else env.config_defaults.get("delta", 1.0)
    k = args.capacity if args.capacity is not None else env.config_defaults.get("capacity",
                                                                                 2000)
    cap = args.cap if args.cap is not None else 3 * k
    vec_fn = env.state_vector
    names = getattr(env, "state_vector_names", None)
    print(f"jax {jax.__version__}; env {env.name} {args.set}; state vector dim "
          f"{env.state_vector_dim}; delta {delta:g}, K {k}, packing cap {cap}")
    key = jax.random.PRNGKey(args.seed)
    k_rho, k_vis, k_easy = jax.random.split(key, 3)
    if args.rho0:
        report("rho_0", vectors(vec_fn, rho0_states(env, args.rho0, k_rho)), delta, cap,
               args.median_sample, names)
    if args.visited:
        t0 = time.perf_counter()
        rollouts = -(-args.visited // env.horizon)
        states = visited_states(env, rollouts, k_vis)
        v = vectors(vec_fn, states)
        print(f"{'':>11s}({rollouts} random-action episodes of {env.horizon} steps in "
              f"{time.perf_counter() - t0:.1f} s, compilation included)")
        report("visited", v, delta, cap, args.median_sample, names)
        step = np.linalg.norm(np.diff(v.reshape(rollouts, env.horizon, -1), axis=1), axis=-1)
        print(f"{'':>11s}distance between consecutive states: median {np.median(step):.2f}, "
              f"{100 * np.mean(step <= delta):.0f}% within delta")
    easy = getattr(env, "easy_initial_state", None)
    if args.easy and easy is not None and getattr(env, "num_objects", 1):
        try:
            v = vectors(vec_fn, easy_states(env, args.easy, k_easy))
        except ValueError as e:  # e.g. no ramp
            print(f"     easy: skipped ({e})")
        else:
            report("easy", v, delta, cap, args.median_sample, names)


if __name__ == "__main__":
    main()
