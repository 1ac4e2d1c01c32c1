"""Closed-loop evaluation: a policy drives routes from several start points per track, and every
challenge on each route (an obstacle passed, a turn taken, a straight driven) is scored done or failed.

Failures: an obstacle challenge fails on contact with it; a turn fails if the car leaves the road, turns
the wrong way round or stalls in it; a straight fails if the car leaves the road (its single lane) on it.
After a failure a safety driver puts the car back on the road just past the point of failure, and the
run goes on, so every later challenge is still scored. Everything is seeded: the same policy, seeds
and weather give the same numbers.
"""

from __future__ import annotations

import bisect
from dataclasses import asdict, dataclass, field

import numpy as np
from tqdm import tqdm

from sim.camera import CameraConfig
from sim.driving import Drive
from sim.errors import check_name
from sim.generate import track_generate
from sim.policies import Policy
from sim.sensors import observe
from sim.track import CAR_HALF_LENGTH, CHALLENGE_KINDS, Challenge
from sim.weather import WEATHERS, apply_weather

EXPERT = "expert"


@dataclass
class Count:
    total: int = 0
    failed: int = 0

    @property
    def pct(self) -> float:
        return 100.0 * self.failed / self.total if self.total else float("nan")


@dataclass(frozen=True)
class ChallengeOutcome:
    """One challenge of one route, scored. ``s`` is where it starts, in metres from the route's start."""

    track_seed: int
    route: int
    index: int  # order along the route
    kind: str  # "obstacle" | "turn" | "straight"
    detail: str  # the obstacle's kind, or the turn's direction ("" for straights)
    s: float
    passed: bool

    @property
    def key(self) -> tuple[int, int, int, str, str]:
        """What identifies the challenge, whoever drove it (its outcome aside)."""
        return (self.track_seed, self.route, self.index, self.kind, self.detail)


@dataclass
class EvaluationResult:
    policy: str
    family: str
    seeds: list[int]
    weather: str
    severity: float
    counts: dict[str, Count] = field(default_factory=lambda: {k: Count() for k in CHALLENGE_KINDS})
    km: float = 0.0
    collisions: int = 0
    departures: int = 0
    interventions: int = 0
    routes: int = 0
    frames: int = 0
    completion_sum: float = 0.0
    abs_error_sum: float = 0.0
    outcomes: list[ChallengeOutcome] = field(default_factory=list)

    @property
    def hit_obstacle_pct(self) -> float:
        return self.counts["obstacle"].pct

    @property
    def missed_turns_pct(self) -> float:
        return self.counts["turn"].pct

    @property
    def straight_mistakes_pct(self) -> float:
        return self.counts["straight"].pct

    @property
    def challenges(self) -> Count:
        return Count(sum(c.total for c in self.counts.values()), sum(c.failed for c in self.counts.values()))

    @property
    def error_rate_pct(self) -> float:
        return self.challenges.pct

    @property
    def route_completion(self) -> float:
        return self.completion_sum / self.routes if self.routes else float("nan")

    def to_dict(self) -> dict:
        km = max(self.km, 1e-9)
        return {
            "policy": self.policy,
            "family": self.family,
            "seeds": self.seeds,
            "weather": self.weather,
            "severity": self.severity,
            "hit_obstacle_pct": self.hit_obstacle_pct,
            "missed_turns_pct": self.missed_turns_pct,
            "straight_mistakes_pct": self.straight_mistakes_pct,
            "error_rate_pct": self.error_rate_pct,
            "counts": {k: asdict(v) for k, v in self.counts.items()},
            "challenges": asdict(self.challenges),
            "route_completion": self.route_completion,
            "collisions_per_km": float(self.collisions / km),
            "lane_departures_per_km": float(self.departures / km),
            "interventions": self.interventions,
            "km": float(self.km),
            "routes": self.routes,
            "frames": self.frames,
            "offline_steering_mae": self.abs_error_sum / self.frames if self.frames else float("nan"),
            "outcomes": [asdict(o) for o in self.outcomes],
        }


def format_result(d: dict) -> str:
    """One line of an evaluation's figures (``EvaluationResult.to_dict()``), as the CLIs print it."""
    c = d["counts"]
    return (
        f"{d['policy']:12s} {d['family']:12s} {d['weather']:7s} "
        f"hit obstacle {d['hit_obstacle_pct']:5.1f}% of {c['obstacle']['total']:3d}  "
        f"missed turns {d['missed_turns_pct']:5.1f}% of {c['turn']['total']:3d}  "
        f"straight mistakes {d['straight_mistakes_pct']:5.1f}% of {c['straight']['total']:3d}  "
        f"error {d['error_rate_pct']:5.1f}%  completion {100 * d['route_completion']:5.1f}%  "
        f"collisions/km {d['collisions_per_km']:.2f}  departures/km {d['lane_departures_per_km']:.2f}"
    )


def _route_seed(seed: int, route: int, weather: str, severity: float) -> np.random.Generator:
    return np.random.default_rng([int(seed), route, WEATHERS.index(weather), round(severity * 1000)])


# one loop that steps the car and scores every challenge as it passes: split, its state would be passed
# around each step; every measured number of the project goes through it, so it stays as one piece
def _drive_route(  # noqa: PLR0912, PLR0915
    drive: Drive,
    policy: Policy | str,
    route: int,
    s0: float,
    s1: float,
    challenges: list[Challenge],
    result: EvaluationResult,
    weather: str,
    severity: float,
    seed: int,
) -> None:
    track, world = drive.track, drive.world
    segs = [c for c in challenges if c.kind != "obstacle"]
    seg_starts = [c.s_start for c in segs]
    by_obstacle = {c.obstacle_index: c for c in challenges if c.kind == "obstacle"}
    status: dict[int, bool | None] = {id(c): None for c in challenges}  # None pending, True done, False failed
    rng = _route_seed(seed, route, weather, severity)
    drive.reset(s0)
    first_failure: float | None = None
    step_len = world.car_cfg.speed * world.car_cfg.control_dt
    max_steps = int(3 * (s1 - s0) / step_len) + 200
    last_check, stall_steps = drive.s, 0
    for _ in range(max_steps):
        if drive.s >= s1:
            break
        label = drive.expert_steer()
        if policy == EXPERT:
            steer = label
        elif policy.sensor is None:
            steer = float(policy(np.zeros(0)))
        else:
            frame = apply_weather(world.render(), weather, severity, rng, world.camera.depth_max)
            steer = float(policy(observe(frame, policy.sensor)))
        if not np.isfinite(steer):
            raise ValueError(f"policy {result.policy!r} returned a non-finite steering ({steer})")
        result.abs_error_sum += abs(steer - label)
        result.frames += 1
        before = drive.s
        res = drive.step(steer)
        result.km += max(0.0, res.s - before) / 1000.0
        stall_steps += 1
        failed_at: Challenge | None = None
        restart = res.s + 1.0
        if res.touched:
            result.collisions += 1
            for k in res.touched:
                ob = track.obstacles[k]
                restart = max(restart, ob.s + ob.half_length + CAR_HALF_LENGTH + 1.0)
                if k in by_obstacle and status[id(by_obstacle[k])] is None:
                    status[id(by_obstacle[k])] = False
        if res.off_road or res.wrong_way or (stall_steps >= 30 and res.s - last_check < 2.0):
            if not res.touched:
                result.departures += 1
            i = bisect.bisect_right(seg_starts, res.s) - 1
            if 0 <= i < len(segs):
                failed_at = segs[i]
        if failed_at is not None and status[id(failed_at)] is None:
            status[id(failed_at)] = False
        if res.touched or res.off_road or res.wrong_way or failed_at is not None:
            result.interventions += 1
            if first_failure is None:
                first_failure = res.s
            drive.reset(min(restart, track.s[-1] - 1.0))
        if stall_steps >= 30:
            last_check, stall_steps = drive.s, 0
        for c in challenges:
            if status[id(c)] is None and c.s_end <= drive.s:
                status[id(c)] = True
    for index, c in enumerate(challenges):
        done = status[id(c)]
        if done is None:  # the route ran out of steps: whatever was left undone has failed
            done = False
        result.counts[c.kind].total += 1
        result.counts[c.kind].failed += 0 if done else 1
        detail = track.obstacles[c.obstacle_index].kind if c.kind == "obstacle" else c.direction
        result.outcomes.append(ChallengeOutcome(seed, route, index, c.kind, detail, round(c.s_start - s0, 1), done))
    reached = (first_failure if first_failure is not None else s1) - s0
    result.completion_sum += float(np.clip(reached / (s1 - s0), 0.0, 1.0))
    result.routes += 1


def evaluate_policy(
    policy: Policy | str,
    family: str,
    seeds: list[int],
    weather: str = "normal",
    severity: float = 0.6,
    starts: int = 3,
    camera: CameraConfig | None = None,
    track_length: float = 900.0,
    name: str | None = None,
    progress: bool = False,
) -> EvaluationResult:
    """Drive ``policy`` (a callable with a ``sensor``, or ``"expert"``) on ``family`` tracks of ``seeds``.

    Without ``camera`` the camera is square at the policy's ``image_size`` where it has one (a policy net
    takes frames of its preset's size), else the default 64×64."""
    worlds = [(family, int(s)) for s in seeds]
    return evaluate_worlds(policy, worlds, weather, severity, starts, camera, track_length, name, progress, family)


def evaluate_worlds(
    policy: Policy | str,
    worlds: list[tuple[str, int]],
    weather: str = "normal",
    severity: float = 0.6,
    starts: int = 3,
    camera: CameraConfig | None = None,
    track_length: float = 900.0,
    name: str | None = None,
    progress: bool = False,
    family: str | None = None,
) -> EvaluationResult:
    """Drive ``policy`` on every (family, track seed) of ``worlds``, e.g. one track on each of many drawn
    worlds (``draw:<seed>``), into one result. Every challenge's outcome carries its track seed, so the
    worlds' track seeds must differ (the track seed of a drawn world is its draw's seed)."""
    check_name("weather", weather, WEATHERS)
    if len({s for _, s in worlds}) != len(worlds):
        raise ValueError("the worlds' track seeds must differ: each challenge's outcome is keyed by its track seed")
    size = getattr(policy, "image_size", None)
    if camera is None and size is not None:
        camera = CameraConfig(width=size, height=size)
    if not 0.0 <= severity <= 1.0:
        raise ValueError(f"weather severity must be in [0, 1], got {severity}")
    label = name or (policy if isinstance(policy, str) else getattr(policy, "name", type(policy).__name__))
    where = family or ",".join(dict.fromkeys(f for f, _ in worlds))
    result = EvaluationResult(str(label), where, [s for _, s in worlds], weather, severity)
    bar = tqdm(total=len(worlds) * starts, desc=f"evaluate {label} on {where}/{weather}", disable=not progress)
    for fam, seed in worlds:
        track = track_generate(fam, seed, track_length)
        drive = Drive(track, camera)
        try:
            challenges = track.challenges()
            for r, (s0, s1) in enumerate(track.start_points(starts)):
                mine = [c for c in challenges if s0 <= (c.s_start + c.s_end) / 2 < s1]
                _drive_route(drive, policy, r, s0, s1, mine, result, weather, severity, seed)
                bar.update(1)
        finally:
            drive.close()
    bar.close()
    return result
