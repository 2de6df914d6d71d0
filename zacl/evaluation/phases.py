"""Hide-and-seek phase detection from the logged per-episode statistics.

Baker et al. (2020) describe four emergent phases of the quadrant game; ZACL's headline
figure is the number of samples until each is reached. The detector reads the host loop's
log records (``metrics.jsonl``: the mean over each log point's finished episodes of the
env's ``ep/...`` statistics, and the team returns), smooths them over a moving window of
``window`` records, and marks each phase the first time its condition holds, in order
(a phase can only be reached after the one before it):

1. ``running_and_chasing``: the seeker wins (seeker return > 0) while the objects stay
   idle during preparation (box and ramp moved less than ``move_idle`` m);
2. ``fort_building``: the door is sealed at the end of preparation in at least
   ``sealed_frac`` of the episodes and the hiders win (hider return > 0);
3. ``ramp_use``: the seeker sees a hider from above ``height`` m (``ep/seen_from_height``)
   in at least ``ramp_frac`` of the episodes and the seeker's return rises again, above
   its lowest windowed value since fort-building by ``rise``;
4. ``ramp_defense``: the hiders move the ramp during preparation (more than ``move_idle``
   m, or lock it) in at least ``defend_frac`` of the episodes and the hider return rises
   again above its lowest value since ramp-use by ``rise``.

Each record gets ``phase/current`` (0 = none yet .. 4) and, once reached,
``phase/<name>_step`` (the env step at which it was first reached). The thresholds are
constructor arguments; the defaults are ours (Baker et al. identify phases by eye from
the same statistics), stated in docs/hide_and_seek.md.
"""

from __future__ import annotations

from collections import deque

PHASES = ("running_and_chasing", "fort_building", "ramp_use", "ramp_defense")


class PhaseDetector:
    def __init__(self, hider: str = "hider", seeker: str = "seeker", window: int = 5,
                 move_idle: float = 0.5, sealed_frac: float = 0.5, height: float = 0.4,
                 ramp_frac: float = 0.3, defend_frac: float = 0.5, rise: float = 2.0):
        self.hider, self.seeker, self.window = hider, seeker, window
        self.move_idle, self.sealed_frac, self.height = move_idle, sealed_frac, height
        self.ramp_frac, self.defend_frac, self.rise = ramp_frac, defend_frac, rise
        self.recent: deque = deque(maxlen=window)
        self.reached: dict[str, int] = {}
        self.low_seeker = float("inf")
        self.low_hider = float("inf")

    def _avg(self, key: str, default: float = 0.0) -> float:
        vals = [r.get(key, default) for r in self.recent]
        vals = [v for v in vals if isinstance(v, int | float)]
        return sum(vals) / len(vals) if vals else default

    @property
    def current(self) -> int:
        return len(self.reached)

    def update(self, rec: dict) -> dict:
        """Feed one log record; returns the ``phase/...`` entries to add to it."""
        self.recent.append(rec)
        hider = self._avg(f"{self.hider}_return")
        seeker = self._avg(f"{self.seeker}_return")
        moved = max(self._avg("ep/box_max_move_prep"), self._avg("ep/ramp_max_move_prep"))
        k = self.current
        if k >= 2:
            self.low_seeker = min(self.low_seeker, seeker)
        if k >= 3:
            self.low_hider = min(self.low_hider, hider)
        ok = False
        if k == 0:
            ok = seeker > 0 and moved < self.move_idle
        elif k == 1:
            ok = self._avg("ep/door_sealed_prep") >= self.sealed_frac and hider > 0
        elif k == 2:
            ok = (self._avg("ep/seen_from_height") >= self.ramp_frac
                  and seeker > self.low_seeker + self.rise)
        elif k == 3:
            defend = max(float(self._avg("ep/ramp_max_move_prep") > self.move_idle),
                         self._avg("ep/ramp_locked_by_hiders_prep"))
            ok = defend >= self.defend_frac and hider > self.low_hider + self.rise
        if ok and len(self.recent) >= min(self.window, 2):
            self.reached[PHASES[k]] = int(rec.get("env_steps", 0))
        out = {"phase/current": self.current}
        out.update({f"phase/{name}_step": step for name, step in self.reached.items()})
        return out


def detector_for(env):
    """The phase detector for ``env``'s game, or None (only the competitive hide-and-seek
    game has phases; the cooperative Ramp-Use task reports ``ep/success`` instead)."""
    if getattr(env, "name", "") != "hide-and-seek":
        return None
    hider, seeker = env.team_names
    return PhaseDetector(hider=hider, seeker=seeker)
