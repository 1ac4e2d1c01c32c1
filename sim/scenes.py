"""The plan of the cloud's scene database: which collections (family, track, weather, severity, frames).

The paper's cloud holds scenes "collected in many different environments", in bad weather as well as
good. A plan spreads each family's scenes over ``tracks`` tracks and puts ``weather_share`` of every
track's scenes in a bad weather, the weathers and graded severities taking turns over tracks and families
so that every family sees several. The robots' own data stay in normal weather, so what a guide knows of
weather reaches a robot only through FIL. Every scene is captured with all three sensors from one render.

Both the cloud's ``collect_scenes`` command and the experiment build their databases from this one plan.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.errors import check_name
from sim.families import family_slug
from sim.weather import WEATHERS

BAD_WEATHERS = tuple(w for w in WEATHERS if w != "normal")  # fil.names.BAD_WEATHERS
DEFAULT_SEVERITIES = (0.3, 0.6, 0.9)
TRACK_STRIDE = 10_000


@dataclass(frozen=True)
class SceneSpec:
    family: str
    seed: int  # track seed
    weather: str
    severity: float
    frames: int

    @property
    def name(self) -> str:
        slug = family_slug(self.family)
        if self.weather == "normal":
            return f"{slug}-{self.seed}-normal"
        return f"{slug}-{self.seed}-{self.weather}-{self.severity:g}"


def scene_plan(
    families: tuple[str, ...] | list[str],
    frames: int,
    tracks: int = 1,
    weather_share: float = 0.0,
    weathers: tuple[str, ...] = BAD_WEATHERS,
    severities: tuple[float, ...] = DEFAULT_SEVERITIES,
    first_seed: int = 1000,
) -> list[SceneSpec]:
    """Collections for ``frames`` scenes per family. Family ``i``'s track ``t`` has seed
    ``first_seed + i + 10000 t`` (track 0 is the seed a one-track database has always used; the stride
    keeps extra tracks clear of audit tracks, 500 above, and of the robots' and evaluations' tracks)."""
    if frames < 1 or tracks < 1:
        raise ValueError("frames and tracks must be at least 1")
    if frames < tracks:
        raise ValueError(f"{frames} scenes cannot be spread over {tracks} tracks")
    if not 0.0 <= weather_share < 1.0:
        raise ValueError(f"weather_share must lie in [0, 1); got {weather_share}")
    if weather_share > 0 and not weathers:
        raise ValueError("a weather share needs at least one bad weather")
    for w in weathers:
        check_name("weather", w, BAD_WEATHERS)
    for s in severities:
        if not 0.0 < s <= 1.0:
            raise ValueError(f"severities must lie in (0, 1]; got {s}")
    out = []
    turn = 0  # weathers and severities take turns over every track of every family
    for i, family in enumerate(families):
        per_track = [frames // tracks + (1 if t < frames % tracks else 0) for t in range(tracks)]
        for t, n in enumerate(per_track):
            seed = first_seed + i + TRACK_STRIDE * t
            bad = round(n * weather_share) if weather_share > 0 else 0
            if n - bad > 0:
                out.append(SceneSpec(family, seed, "normal", 0.0, n - bad))
            if bad > 0:
                w = weathers[turn % len(weathers)]
                sev = severities[(turn // len(weathers)) % len(severities)]
                out.append(SceneSpec(family, seed, w, float(sev), bad))
                turn += 1
    return out


def plan_summary(plan: list[SceneSpec]) -> dict:
    """Scenes by family, by weather and by (weather, severity): the database's composition."""
    by_family: dict[str, int] = {}
    by_weather: dict[str, int] = {}
    by_severity: dict[str, int] = {}
    for s in plan:
        by_family[s.family] = by_family.get(s.family, 0) + s.frames
        by_weather[s.weather] = by_weather.get(s.weather, 0) + s.frames
        if s.weather != "normal":
            key = f"{s.weather} {s.severity:g}"
            by_severity[key] = by_severity.get(key, 0) + s.frames
    tracks = {(s.family, s.seed) for s in plan}
    return {
        "scenes": sum(s.frames for s in plan),
        "tracks": len(tracks),
        "by_family": by_family,
        "by_weather": by_weather,
        "by_weather_severity": by_severity,
    }
