"""Training speed of two checkouts of zacl side by side: before and after, as a ratio.

    git worktree add --detach /tmp/zacl-old COMMIT
    python benchmarks/checkout_ab.py /tmp/zacl-old . [--env hide-and-seek] [--algos zacl,mappo]
        [--rounds 2] [--iters 5] [--set network=mlp --set hidden=64,64]

Each figure comes from a fresh process that imports the checkout's ``zacl`` (through
PYTHONPATH), builds the env's default config for the algo (with ``--set`` overrides), and
times plain ``iterate_many`` on one device (``--set devices=...`` is not supported): ``--iters``
iterations per compiled call, two warm-up calls, then the best of 3 calls. The warm-up does
not fill ZACL's buffer (at the default 5 iterations per call predator-prey's 2000 states
are about 60% full after it, hide-and-seek's 10,000 less), so this times a buffer still
filling, the same for both checkouts. The two checkouts take turns
in ABBA order (round 1 A then B, round 2 B then A, ...), since on this shared VM the first
of two back-to-back processes was often the faster; the ratio reported is the geometric
mean of the rounds' ratios. Plain ``iterate_many`` exists in every version, so this works
against old commits, which the host loop's chunk (``zacl bench``) would not. Run it on a
quiet machine. Not part of CI.

``--servers``: fresh processes, one figure each, spread widely on the 2-core VM, so this
mode keeps one server process per checkout (compiled once, warmed up, its state carried on
from call to call) and times one call in each in turn, A B B A, ``--rounds`` pairs of calls
per pair of servers, ``--pairs`` pairs of servers (``benchmarks/python_ab.py``'s method);
it prints the mean of the pairs' speed ratios with its 95% bootstrap interval.
``--b-devices D`` (with ``--servers``) times the after checkout as ``zacl train`` runs one
seed on D cores: its host loop's chunk with the envs split over D host devices
(``shard=envs``); the before checkout stays on one device, as the code of the time ran.
The chunk's own work (its ``lax.cond`` per iteration, the stop poll, the non-finite check)
then counts against the after checkout, so the ratio is the speed a user of ``zacl train``
sees, not only what the code change and the split gain.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from python_ab import Server, serve_calls, summary, take_turns  # noqa: E402 (beside this file)


def _worker(env_name: str, algo: str, iters: int, sets: list[str]) -> None:
    import time

    import jax

    import zacl

    fn, ts, steps = _plain(env_name, algo, iters, sets)
    fn = fn.lower(ts).compile()
    for _ in range(2):
        ts, _ = fn(ts)
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(fn(ts))
        best = min(best, time.perf_counter() - t)
    print(json.dumps({"zacl": os.path.dirname(zacl.__file__), "sps": steps / best}))


def _serve(env_name: str, algo: str, iters: int, sets: list[str], devices: int) -> None:
    """A server (``--servers``): the checkout's plain ``iterate_many`` on one device, or with
    ``devices`` > 1 (XLA_FLAGS already giving that many host devices) the host loop's chunk
    with the envs split over them; then :func:`python_ab.serve_calls`."""
    import zacl
    from zacl.config import TrainConfig, apply_overrides

    where = os.path.dirname(zacl.__file__)
    if devices > 1:
        import dataclasses

        from zacl.bench import compiled_chunk

        base = TrainConfig.for_env(env_name, algo)
        cfg = apply_overrides(base, sets)
        over = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)
                if getattr(cfg, f.name) != getattr(base, f.name)}
        call, state, steps, compile_s = compiled_chunk(env_name, algo, iters, devices=devices,
                                                       shard="envs", **over)
    else:
        import time

        fn, state, steps = _plain(env_name, algo, iters, sets)
        t = time.perf_counter()
        call = fn.lower(state).compile()
        compile_s = time.perf_counter() - t
    serve_calls(call, state, {"zacl": where, "steps_per_call": steps, "compile_s": compile_s,
                              "devices": devices})


def _plain(env_name: str, algo: str, iters: int, sets: list[str]):
    """``(jitted iterate_many, initial state, env steps per call)`` of the checkout's trainer
    for the env's default config (with ``sets``), on one device."""
    import jax

    from zacl.config import TrainConfig, apply_overrides
    from zacl.envs import make

    env = make(env_name)
    cfg = apply_overrides(TrainConfig.for_env(env_name, algo), sets) if sets else \
        TrainConfig.for_env(env_name, algo)
    try:  # the composed trainer; older versions had it in the learner
        from zacl.trainer import make_trainer

        tr = make_trainer(env, cfg)
    except ImportError:
        from zacl.learner.mappo import Trainer

        tr = Trainer(env, cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    return jax.jit(lambda s: tr.iterate_many(s, iters)), ts, iters * tr.steps_per_iteration


def _servers(args, algo: str) -> dict:
    """``--servers``: the two checkouts' servers taking turns (python_ab.take_turns)."""
    def make(p: int):
        checkout = (args.a, args.b)[p]
        devices = args.b_devices if p == 1 else 1
        env = dict(os.environ, PYTHONPATH=os.path.abspath(checkout), ZACL_DEVICES=str(devices))
        if devices > 1:
            flags = env.get("XLA_FLAGS", "")
            env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}"
        cmd = [sys.executable, os.path.abspath(__file__), "--serve", args.env, algo,
               str(args.iters), str(devices), *[x for s in args.set for x in ("--set", s)]]
        server = Server(cmd, env=env, cwd="/")
        try:
            _check_import(server.info["zacl"], checkout)
        except BaseException:
            server.close()
            raise
        return server

    return take_turns(make, args.rounds, args.pairs, algo)


def _check_import(got: str, checkout: str) -> None:
    want = os.path.join(os.path.abspath(checkout), "zacl")
    if os.path.realpath(got) != os.path.realpath(want):
        raise SystemExit(f"imported {got}, not {want}: is zacl installed "
                         "non-editable somewhere that shadows PYTHONPATH?")


def _run(checkout: str, args, algo: str) -> float:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(checkout), ZACL_DEVICES="1")
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", args.env, algo,
           str(args.iters), *[x for s in args.set for x in ("--set", s)]]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd="/")
    if out.returncode != 0:
        raise SystemExit(f"{checkout} ({algo}) failed:\n{out.stderr[-2000:]}")
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    _check_import(rec["zacl"], checkout)
    return rec["sps"]


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        env_name, algo, iters = sys.argv[2], sys.argv[3], int(sys.argv[4])
        sets = [sys.argv[i + 1] for i in range(5, len(sys.argv), 2)]
        _worker(env_name, algo, iters, sets)
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "--serve":
        env_name, algo, iters, devices = sys.argv[2], sys.argv[3], int(sys.argv[4]), \
            int(sys.argv[5])
        _serve(env_name, algo, iters, [sys.argv[i + 1] for i in range(6, len(sys.argv), 2)],
               devices)
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", help="the 'before' checkout (a directory holding zacl/)")
    ap.add_argument("b", help="the 'after' checkout")
    ap.add_argument("--env", default="predator-prey")
    ap.add_argument("--algos", default="zacl,mappo")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--iters", type=int, default=5, help="iterations per compiled call")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for both (as zacl train's --set)")
    ap.add_argument("--servers", action="store_true",
                    help="one server process per checkout, calls taking turns (see above)")
    ap.add_argument("--pairs", type=int, default=2,
                    help="with --servers: pairs of servers, one after the other")
    ap.add_argument("--b-devices", type=int, default=1, metavar="D",
                    help="with --servers: the after checkout's host-loop chunk, envs split "
                         "over D host devices")
    args = ap.parse_args()
    if args.b_devices > 1 and not args.servers:
        ap.error("--b-devices needs --servers")
    fixed = [x for x in args.set if x.split("=", 1)[0].strip() in
             ("devices", "shard", "iters_per_call")]
    if args.b_devices > 1 and fixed:
        ap.error(f"--set {fixed[0]}: --b-devices sets devices, shard and the chunk's length")
    if args.rounds < 1 or args.pairs < 1 or args.b_devices < 1:
        ap.error("--rounds, --pairs and --b-devices must be at least 1")
    for c in (args.a, args.b):
        if not os.path.isfile(os.path.join(c, "zacl", "__init__.py")):
            ap.error(f"{c} holds no zacl/ package")
    for algo in args.algos.split(","):
        if args.servers:
            got = _servers(args, algo)
            med = got["median_sps"]
            print(f"{algo} on {args.env}{' ' + ' '.join(args.set) if args.set else ''}: before "
                  f"{med[0]:,.0f}, after {med[1]:,.0f} env steps/s (medians; after on "
                  f"{args.b_devices} device(s)); after / before {summary(got)}", flush=True)
            continue
        ratios = []
        for r in range(args.rounds):
            order = (args.a, args.b) if r % 2 == 0 else (args.b, args.a)
            sps = {c: _run(c, args, algo) for c in order}
            ratios.append(sps[args.b] / sps[args.a])
            print(f"round {r + 1}: {algo}: before {sps[args.a]:,.0f}, after {sps[args.b]:,.0f} "
                  f"env steps/s (x{ratios[-1]:.2f})", flush=True)
        g = math.exp(sum(map(math.log, ratios)) / len(ratios))
        print(f"{algo} on {args.env}{' ' + ' '.join(args.set) if args.set else ''}: after / "
              f"before x{g:.2f} (geometric mean of {len(ratios)} round(s))", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
