"""Capture the cloud's scene database in sim: unlabeled multi-sensor scenes in many environments.

    manage.py collect_scenes --families industrial,coast,town,rural,highway --frames 2000 [--audit-frames 300]
                             [--tracks 4] [--weather-share 0.4 --weathers rain,snow,fog,dust --severities 0.3,0.6,0.9]

Every scene is captured with all three sensors from one render, or one render a frame size where
FIL_FRAME_SIZES gives a sensor another (e.g. rgb=96: rgb at 96x96, depth and segmentation at 64x64,
from the same pose). Each family's scenes are spread over
--tracks tracks; with --weather-share, that share of every track's scenes is captured in a bad weather,
the weathers and graded severities taking turns (sim.scenes.scene_plan, the plan the experiment uses too).
A family may be a world drawn from the prior (draw:<seed>, sim.prior); draws of the validation, test and
reserve ranges are refused like the held-out family.
Without it, --weathers names one weather per family, cycled (the older form). The held-out and validation
families are refused: the cloud must never see them. An optional audit subset, planned the same way, is
expert-labelled and only measures label quality; it is never trained on. --stride N captures a scene
every N steps of the car (the test bed's database takes 3: more distinct obstacles and turns for the
same number of scenes). --expert-labels keeps the expert's steering with every scene for the label oracle
(manage.py label_oracle), the reference of perfect fusion that only simulation can give.
"""

from __future__ import annotations

from pathlib import Path

from django.conf import settings
from django.core.management.base import BaseCommand, CommandError

from cloud_server.federation.frames import collection_frame_sizes
from cloud_server.federation.models import SceneCollection
from fil.presets import FRAME_SIZE
from sim.collect import CollectConfig, collect
from sim.errors import UnknownNameError
from sim.families import family_get, family_slug, family_unseen
from sim.scenes import DEFAULT_SEVERITIES, SceneSpec, plan_summary, scene_plan
from sim.weather import WEATHERS


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x)
    except ValueError:
        raise CommandError(f"expected comma-separated numbers, got {text!r}") from None


class Command(BaseCommand):
    help = "Capture unlabeled multi-sensor scenes from sim into the cloud's scene database."

    def add_arguments(self, parser) -> None:
        parser.add_argument("--families", default="industrial,coast,town,rural,highway")
        parser.add_argument("--frames", type=int, default=2000, help="scenes per family")
        parser.add_argument("--audit-frames", type=int, default=0, help="expert-labelled audit scenes per family")
        parser.add_argument("--seed", type=int, default=1000, help="first track seed (robots use small seeds)")
        parser.add_argument("--weathers", default="normal", help="comma-separated weathers, cycled over families")
        parser.add_argument("--severity", type=float, default=0.5, help="without --weather-share: the severity")
        parser.add_argument("--tracks", type=int, default=1, help="tracks per family, the scenes spread over them")
        parser.add_argument("--weather-share", type=float, default=0.0, help="share of scenes in bad weather")
        parser.add_argument(
            "--severities",
            default=",".join(f"{s:g}" for s in DEFAULT_SEVERITIES),
            help="with --weather-share: graded severities, taking turns",
        )
        parser.add_argument(
            "--stride",
            type=int,
            default=1,
            help="a scene every STRIDE steps of the car: the same number of scenes over STRIDE times the road",
        )
        parser.add_argument(
            "--expert-labels",
            action="store_true",
            help="keep the expert's steering with every scene, for the label oracle only (manage.py label_oracle): "
            "a reference that exists in simulation alone; fusion, guides and the API never read it",
        )
        parser.add_argument("--replace", action="store_true", help="recapture collections that exist")

    def handle(self, *args, **o) -> None:
        families = [f for f in o["families"].split(",") if f]
        weathers = [w for w in o["weathers"].split(",") if w]
        for f in families:
            try:
                family_get(f)
            except (UnknownNameError, ValueError) as e:
                raise CommandError(str(e)) from None
            if why := family_unseen(f):
                raise CommandError(f"{f!r} is {why}: the cloud's scene database must never hold it")
        for w in weathers:
            if w not in WEATHERS:
                raise CommandError(f"unknown weather {w!r}; valid: {', '.join(WEATHERS)}")
        self.graded = o["weather_share"] > 0
        if o["stride"] < 1:
            raise CommandError(f"--stride is a whole number of steps, at least 1; got {o['stride']}")
        self.stride, self.expert_labels = o["stride"], o["expert_labels"]
        plans = {False: self._plan(o, families, weathers, o["frames"], o["seed"])}
        if o["audit_frames"] > 0:
            plans[True] = self._plan(o, families, weathers, o["audit_frames"], o["seed"] + 500)
        root = Path(settings.FIL_SCENE_DIR)
        for audit, plan in plans.items():
            summary = plan_summary(plan)
            self.stdout.write(
                f"{'audit' if audit else 'scene database'}: {summary['scenes']} scenes over {summary['tracks']} "
                f"tracks; by weather {summary['by_weather']}"
            )
            for spec in plan:
                self._collect(root, spec, audit, o["replace"])

    def _plan(self, o: dict, families: list[str], weathers: list[str], frames: int, seed: int) -> list[SceneSpec]:
        try:
            if o["weather_share"] > 0:
                bad = tuple(w for w in weathers if w != "normal") or tuple(w for w in WEATHERS if w != "normal")
                return scene_plan(
                    families, frames, o["tracks"], o["weather_share"], bad, _floats(o["severities"]), seed
                )
            plan = scene_plan(families, frames, o["tracks"], first_seed=seed)
        except ValueError as e:
            raise CommandError(str(e)) from None
        # the older form: one weather per family, cycled over the families
        index = {f: i for i, f in enumerate(families)}
        out = []
        for s in plan:
            w = weathers[index[s.family] % len(weathers)]
            out.append(SceneSpec(s.family, s.seed, w, o["severity"] if w != "normal" else 0.0, s.frames))
        return out

    def _collect(self, root: Path, spec: SceneSpec, audit: bool, replace: bool) -> None:
        # graded weather scenes carry their severity in the name; the older one-weather form kept its names
        base = spec.name if self.graded else f"{family_slug(spec.family)}-{spec.seed}-{spec.weather}"
        name = f"{'audit-' if audit else ''}{base}"
        folder = root / name
        if SceneCollection.objects.filter(name=name).exists() and not replace:
            had = collection_frame_sizes(folder)
            if had == settings.FIL_FRAME_SIZES or had is None:
                self.stdout.write(f"{name}: exists, kept (use --replace to recapture)")
                return
            # captured at other sizes than FIL_FRAME_SIZES: no model of today's sizes could label it
            self.stdout.write(f"{name}: captured at {had}, FIL_FRAME_SIZES is {settings.FIL_FRAME_SIZES}: recaptured")
        sizes = tuple((s, px) for s, px in settings.FIL_FRAME_SIZES.items() if px != FRAME_SIZE)
        cfg = CollectConfig(
            spec.family,
            spec.seed,
            spec.frames,
            unlabeled=not (audit or self.expert_labels),
            weather=spec.weather,
            severity=spec.severity,
            sizes=sizes,
            stride=self.stride,
        )
        stats = collect(cfg, folder)
        SceneCollection.objects.update_or_create(
            name=name,
            defaults={
                "family": spec.family,
                "seed": cfg.seed,
                "weather": spec.weather,
                "severity": cfg.severity,
                "frames": stats.frames,
                "folder": str(folder),
                "audit": audit,
            },
        )
        self.stdout.write(f"{name}: {stats.frames} scenes in {folder}")
