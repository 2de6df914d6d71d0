"""zacl's training under two Python interpreters (two jax versions), taking turns (issue 14).

    python benchmarks/python_ab.py PYTHON_A PYTHON_B [--rounds 10] [--pairs 2]
        [--ways zacl2,mappo2] [--json F]

Each PYTHON is an interpreter with zacl installed, e.g. ``.venv/bin/python`` (Python 3.11,
jax 0.10) and a 3.12 venv's (jax 0.12). The settings are issue 14's matched ones, as
``benchmarks/vs_jaxmarl.py`` times them: 100 envs x 80 steps, 4 epochs, 2 minibatches,
64-64 MLPs, lr 5e-4, one seed, the host loop's chunk of 10 iterations.

Fresh processes, one figure each, spread too widely on the 2-core VM to compare two
interpreters (the same one gave 29k to 41k env steps/s for ZACL, process after process).
So each interpreter runs a server process that compiles the chunk once, warms it up and
then times one call whenever asked; the driver asks the two in turn, A B B A, round after
round, so only one of them runs at a time and a drift of the machine falls on both. Each
pair of neighbouring calls gives a ratio B / A; the script prints the medians, every ratio
and the 95% bootstrap interval of their mean. ``--pairs`` starts that many pairs of
servers one after the other (the order of the first call alternating), so that one
process's luck (its memory layout, its threads' placement) does not decide the result.
Run it on a quiet machine; not part of CI.

``--ways`` picks by a short name: ``mappo``, ``zacl`` (one device) and ``mappo2``,
``zacl2`` (one seed's envs over 2 devices: ``zacl train``'s default on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from vs_jaxmarl import ENVS, ITERS, STEPS, ZACL_WAYS  # noqa: E402  (the matched settings)

WAYS = {"mappo": "zacl MAPPO", "zacl": "zacl ZACL",
        "mappo2": "zacl MAPPO, envs over 2 devices", "zacl2": "zacl ZACL, envs over 2 devices"}


def serve(way: str) -> None:
    """The server: compile and warm up ``way``'s chunk, print ``READY`` and a JSON line, then
    time one call (carrying the state on) for every ``run`` read from stdin."""
    algo, over = ZACL_WAYS[WAYS[way]]
    if over.get("devices"):
        from zacl.bench import expose_host_devices

        expose_host_devices(int(over["devices"]))
    from zacl.bench import compiled_chunk

    call, state, steps, compile_s = compiled_chunk(
        "predator-prey", algo, ITERS, num_envs=ENVS, rollout_len=STEPS, epochs=4,
        minibatches=2, hidden=(64, 64), lr=5e-4, **over)
    serve_calls(call, state, {"compile_s": compile_s, "steps_per_call": steps})


def serve_calls(call, state, info: dict, warmup: int = 2) -> None:
    """The server's side of :class:`Server`: ``warmup`` calls of ``call(state)`` (whose
    outputs start with the next state; ZACL's buffer fills, as in vs_jaxmarl's timing), then
    ``READY`` and ``info`` (with jax's version) as JSON, then one timed call, carrying the
    state on, for every ``run`` line on stdin."""
    import jax

    for _ in range(warmup):
        state = jax.block_until_ready(call(state))[0]
    print("READY " + json.dumps({**info, "jax": jax.__version__}), flush=True)
    for line in sys.stdin:
        if line.strip() != "run":
            break
        t = time.perf_counter()
        state = jax.block_until_ready(call(state))[0]
        print(json.dumps({"s": time.perf_counter() - t}), flush=True)


class Server:
    """One server process running ``cmd`` (a command line that ends up in :func:`serve`'s
    protocol: ``READY {json}``, then one ``{"s": seconds}`` line per ``run`` read), with
    ``env`` as its environment; its stderr goes to a temporary file, shown if it fails."""

    def __init__(self, cmd: list[str], env: dict | None = None, cwd: str | None = None):
        self.err = tempfile.TemporaryFile(mode="w+")
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=self.err, text=True, bufsize=1, env=env, cwd=cwd)
        self.info = json.loads(self._line("READY ")[len("READY "):])

    def _line(self, prefix: str = "") -> str:
        while True:
            line = self.p.stdout.readline()
            if not line:
                self.err.seek(0)
                raise SystemExit(f"a server ({self.p.args[0]}) ended (exit {self.p.wait()}):"
                                 f"\n{self.err.read()[-3000:]}")
            if line.startswith(prefix):
                return line

    def time_call(self) -> float:
        try:
            self.p.stdin.write("run\n")
        except BrokenPipeError:  # it has ended: say why
            self._line("{")
        return json.loads(self._line("{"))["s"]

    def close(self) -> None:
        """Ask the server to stop (end of its stdin); kill it if it has not within 60 s."""
        if self.p.poll() is None:
            try:
                self.p.stdin.close()
                self.p.wait(timeout=60)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.p.kill()
                self.p.wait()
        self.err.close()


def order(rounds: int) -> list[int]:
    """Which server (0 = A, 1 = B) each call goes to: A B B A, round after round."""
    return [0, 1, 1, 0] * (rounds // 2) + ([0, 1] if rounds % 2 else [])


def pair_ratios(seq: list[int], secs: list[float]) -> list[float]:
    """Speed of B over speed of A (A's seconds over B's) for each neighbouring pair of
    calls (positions 0-1, 2-3, ...)."""
    out = []
    for i in range(0, len(seq) - 1, 2):
        a, b = (secs[i], secs[i + 1]) if seq[i] == 0 else (secs[i + 1], secs[i])
        out.append(a / b)
    return out


def take_turns(make, rounds: int, pairs: int, label: str) -> dict:
    """Time two servers taking turns: ``pairs`` times, start ``make(0)`` (A) and ``make(1)``
    (B) (the first to start alternating), ask them for ``rounds`` pairs of calls in
    :func:`order`, and close them. Returns every call's seconds per side, the speed ratio
    B / A of each neighbouring pair of calls (each side's ``steps_per_call`` over its
    seconds), the medians in env steps/s, the 95% bootstrap interval of the ratios' mean, the
    mean ratio of each pair of servers and the servers' ``info``; prints each pair of
    servers' medians and ratios."""
    from zacl.experiments.stats import bootstrap_ci

    seq = order(rounds)
    ratios, secs, info, means = [], [[], []], [None, None], []
    for k in range(pairs):
        first = k % 2  # which side starts (and compiles) first
        servers: list = [None, None]
        try:
            for p in (first, 1 - first):
                servers[p] = make(p)
                info[p] = servers[p].info
            q = seq if first == 0 else [1 - p for p in seq]  # B A A B when B began
            s = [servers[p].time_call() for p in q]
        finally:
            for sv in servers:
                if sv is not None:
                    try:
                        sv.close()
                    except OSError as e:  # the other one is closed all the same
                        print(f"closing a server: {e}", file=sys.stderr)
        scale = info[1]["steps_per_call"] / info[0]["steps_per_call"]
        r = [x * scale for x in pair_ratios(q, s)]
        ratios += r
        for p, t in zip(q, s, strict=True):
            secs[p].append(t)
        sps = [info[p]["steps_per_call"] / statistics.median(secs[p][-rounds:]) for p in (0, 1)]
        means.append(statistics.fmean(r))
        print(f"{label} servers {k + 1}/{pairs}: A {sps[0]:,.0f}, B {sps[1]:,.0f} env steps/s"
              f" (medians); B / A per pair: {', '.join(f'{x:.2f}' for x in r)} (mean "
              f"{means[-1]:.3f})", flush=True)
    med = [info[p]["steps_per_call"] / statistics.median(secs[p]) for p in (0, 1)]
    # The interval treats every pair of calls as independent; the means per pair of servers
    # ("server_means") show whether one process's luck moved it.
    return {"seconds": secs, "ratios_b_over_a": ratios, "median_sps": med,
            "ci": list(bootstrap_ci(ratios)), "server_means": means, "info": info}


def summary(got: dict) -> str:
    """``take_turns``' result in words: the mean ratio, its interval, the pairs above 1 and
    the means per pair of servers."""
    r, (lo, hi) = got["ratios_b_over_a"], got["ci"]
    return (f"mean {statistics.fmean(r):.3f} [{lo:.3f}, {hi:.3f}] over {len(r)} pairs, "
            f"{sum(x > 1 for x in r)} above 1; per pair of servers "
            f"{', '.join(f'{m:.3f}' for m in got['server_means'])}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("python_a", nargs="?")
    ap.add_argument("python_b", nargs="?")
    ap.add_argument("--rounds", type=int, default=10,
                    help="pairs of calls per pair of servers (default 10)")
    ap.add_argument("--pairs", type=int, default=2,
                    help="pairs of servers, one after the other (default 2)")
    ap.add_argument("--ways", default="zacl2,mappo2")
    ap.add_argument("--json", type=Path, help="also write every figure here")
    ap.add_argument("--serve", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.serve:
        serve(a.serve)
        return
    if not a.python_b:
        ap.error("two interpreters are needed: PYTHON_A PYTHON_B")
    ways = [w.strip() for w in a.ways.split(",") if w.strip()]
    bad = [w for w in ways if w not in WAYS]
    if bad or not ways:
        ap.error(f"--ways: unknown {bad}; choose from {', '.join(WAYS)}")
    if a.rounds < 1 or a.pairs < 1:
        ap.error("--rounds and --pairs must be at least 1")
    pys = [a.python_a, a.python_b]
    for py in pys:
        if not Path(py).exists():
            ap.error(f"{py}: no such interpreter")
    report = {}
    for w in ways:
        got = take_turns(lambda p, w=w: Server([pys[p], __file__, "--serve", w]), a.rounds,
                         a.pairs, w)
        med, info = got["median_sps"], got["info"]
        print(f"{w}: A (jax {info[0]['jax']}) {med[0]:,.0f}, B (jax {info[1]['jax']}) "
              f"{med[1]:,.0f} env steps/s (medians of {len(got['seconds'][0])} calls); B / A "
              f"{summary(got)}", flush=True)
        report[w] = got
    if a.json:
        a.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
