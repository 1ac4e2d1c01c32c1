"""The experiment's configuration: one frozen dataclass, sized by name (smoke, quick, full, paper-2026-12)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace

from fil import names

SENSORS = names.SENSORS
WEATHERS = names.WEATHERS
DEFAULT_ROBOTS = (("rgb", "town"), ("depth", "rural"), ("segmentation", "highway"))
SCENE_FAMILIES = ("industrial", "coast", "town", "rural", "highway")
WEATHER_MODEL = "physical-2026-12-16"  # sim.weather.WEATHER_MODEL, without importing the world (a test pins it)
SPLITS = ("test", "validation")  # which unseen family the policies are driven in
WORLDS = ("named", "draws")  # the named families of sim.families, or worlds drawn from sim.prior per seed
MAX_DRAWS = 100  # draws of one range a seed may take: seed s takes [lo + 100 s, lo + 100 s + n)
MAX_DRAW_SEED = 100  # seeds 0..99 keep every range's draws inside it

# Declared before any number is looked at; the report prints these first, and every other comparison is
# secondary. Differences are arm minus baseline, in points of challenges failed (negative: the arm fails less).
PRIMARY_ENDPOINTS: tuple[dict, ...] = tuple(
    ep
    for sensor in SENSORS
    for ep in (
        {
            "name": f"{sensor}: Table 1, guide vs local",
            "sensor": sensor,
            "arm": "guide-median",
            "baseline": "local",
            "weathers": "normal",
        },
        {
            "name": f"{sensor}: Table 2 (informative weathers), transferred vs general",
            "sensor": sensor,
            "arm": "fil-median",
            "baseline": "local",
            "weathers": "informative",
        },
    )
)
# A weather is informative for a sensor when the two arms of its Table 2 endpoint, pooled (so that the
# choice favours neither), fail at least this many points fewer challenges than the never-steering floor:
# a cell where learned policies do no better than not steering measures the weather model, not FIL.
INFORMATIVE_MARGIN_PP = 5.0
# Where a config carries the weather check (``fil-experiment weather``: on the validation family, a policy
# of each sensor trained on each weather's own data, driven in it), a bad weather is informative for a
# sensor when that policy failed at most this share of challenges: a cell that even it cannot clear
# measures the weather model, not FIL, and is left out of the headline whatever the arms do.
WEATHER_CHECK_MAX_PCT = 25.0

# Which design choice was made on which split (the test family is driven only for the reported tables).
CHOICES: dict[str, dict[str, str]] = {
    "sizes (frames, epochs, scenes) of paper-2026-12": {
        "split": "test",
        "note": "set before the validation family existed, from the first full run's test-family results (2026-12-12)",
    },
    "the robots' recipe of full (tracks, frames, epochs, loss weighting)": {
        "split": "validation",
        "note": "the imitation study, 4 seeds, reports/imitation (2026-12-16): twelve tracks beat one on the "
        "validation family for depth and segmentation and in every robot's own family; steering weighting "
        "did not help",
    },
    "the cloud's scene database of full (tracks, weather share, severities)": {
        "split": "none",
        "note": "from issue 13's text (the paper's database: many environments, bad weather); not tuned",
    },
    "the guides' obstacle sampling of full (a scene with an obstacle ahead 4x an epoch)": {
        "split": "validation",
        "note": "the guides' study, 4 seeds of full-2026-12-16, reports/guides (2026-12-17): against the same "
        "labels once an epoch, rgb -1.6 pp (helps), depth +0.0, segmentation -1.6 (within noise); the rule "
        "stated before the arm ran (hurts for no sensor, mean below zero) adopts it. The repeat (4) was set by "
        "arithmetic on seed 1's scenes (avoidance frames from 10% to a robot's ~20%), not tuned",
    },
    "rgb's preset in full (`fine`: the stride-1 stem, for its robots and so its guide and transfers)": {
        "split": "validation",
        "note": "the guides' study, arm more-obstacles-rgb-fine, 4 seeds of full-2026-12-16, reports/guides "
        "(2026-12-17): the rgb robots retrained with fine as uploads, against the run's: guides rgb +2.4 pp, "
        "segmentation -1.2 (within noise), depth -4.4 (unclear), mean -1.1; the rule stated before the arm "
        "ran (hurts for no sensor, mean below zero) adopts it. The fused labels erred less on the avoidance "
        "frames (0.0751 against 0.0797) and more elsewhere; the imitation study had found fine rgb robots "
        "hit 13% of their own family's obstacles against 41%",
    },
    "rgb's input size in full (`fine96`: fine's layers on 96x96 frames; its robots' data and the cloud's rgb "
    "scenes captured at 96, depth and segmentation at 64)": {
        "split": "validation",
        "note": "the imitation study, recipes twelve-tracks-fine96 vs twelve-tracks-fine, 4 seeds, reports/"
        "imitation-size (2026-12-17): obstacles hit in the validation family 22.4% vs 57.2% (-34.9 pp, helps), "
        "all challenges -9.5 (within noise); the studies' rule (helps somewhere, hurts nowhere) adopts it. "
        "128x128 not tried",
    },
    "the cloud's scene database size of full (2,400 scenes a family over 12 tracks, was 800 over 4)": {
        "split": "validation",
        "note": "the guides' study, 4 seeds of full-2026-12-16, reports/guides (2026-12-16): three times the "
        "scenes took the depth guide from 64.0% to 13.6% of challenges failed and segmentation's from 16.7% to "
        "10.7% (both helps); six times did not beat three; expert labels and leaving out the weathers depth "
        "cannot see were within noise",
    },
    "the informative weathers of full (the weather check)": {
        "split": "validation",
        "note": "reports/weather (2026-12-16, 2 seeds): a policy trained on each weather's own data, driven in it; "
        "depth in rain (33.2%) and snow (32.8%) failed more than 25%, so those cells are left out of full's headline",
    },
    "primary endpoints and informative-weather rule": {
        "split": "none",
        "note": "declared in experiments/config.py before the 8-seed run; the rule pools both arms",
    },
    "evaluation tracks, starts, severity": {"split": "none", "note": "kept from the first full run"},
}


# transfer name -> (the guide's fusion rule, how deep the fine-tuning goes: fil.transfer.TRANSFER_LAYERS)
TRANSFER_NAMES: dict[str, tuple[str, str]] = {
    "median": ("median", "head"),  # the paper: frozen features, trained head
    "median-block": ("median", "block"),
    "median-all": ("median", "all"),
    "mean": ("mean", "head"),
    "sensor_median": ("sensor_median", "head"),
    "error_weighted": ("error_weighted", "head"),
}


@dataclass(frozen=True)
class ExperimentConfig:
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8)
    robots: tuple[tuple[str, str], ...] = DEFAULT_ROBOTS  # (sensor, private family)
    robots_per_sensor: int = 2  # FedAvg needs at least two robots of a sensor
    frames: int = 2000  # demonstrations per robot
    scene_families: tuple[str, ...] = SCENE_FAMILIES
    scene_frames: int = 800  # cloud scenes per family (unlabeled)
    audit_frames: int = 200  # expert-labelled scenes, only to measure label quality
    heldout: str = "neighborhood"  # the test family: driven only for the reported tables
    validation: str = "suburb"  # the validation family: driven only for design choices
    weathers: tuple[str, ...] = WEATHERS
    severity: float = 0.6
    eval_tracks: int = 2  # held-out tracks per experiment seed
    eval_track_length: float = 900.0
    eval_starts: int = 3
    eval_robots: int = 2  # robots per sensor whose own policies are evaluated (1 halves the cost)
    preset: str = "fast"  # every policy's net (fil.presets), unless sensor_presets names another for its sensor
    # local (general) and FedAvg training. 12 epochs (300 updates on 1,600 frames) left the depth policies
    # barely better than predicting the mean steering in a first full run, so they get 30.
    epochs: int = 30
    oracle_epochs: int = 12  # the oracle sees 6x the frames per epoch (1,800 updates in 12 epochs)
    guide_epochs: int = 12
    transfer_epochs: int = 15
    fedavg_local_epochs: int = 2  # local epochs per FedAvg round; rounds = epochs / this
    lr: float = 1e-3
    l2: float = 1e-5
    rules: tuple[str, ...] = ("median", "mean")
    # added 2026-12-16 (the imitation study, issue 13); at these defaults a config digests as it did before
    robot_tracks: int = 1  # own-family tracks each robot demonstrates on, its frames spread over them
    weighting: str = "none"  # BC loss weighting of local training (fil.weighting): none, steer
    scene_tracks: int = 1  # tracks per family in the cloud's scene database
    scene_weather_share: float = 0.0  # share of cloud scenes in bad weather, graded severities (sim.scenes)
    transfers: tuple[str, ...] = ("median", "median-block", "mean")  # experiments.pipeline.TRANSFERS
    own_family: bool = False  # also drive each local policy on unseen tracks of its own family
    # the weather model a run is made under (sim.weather.WEATHER_MODEL); the 8-seed run of 2026-12 had the
    # one before, so its config names that one and this checkout only reports it
    weather_model: str = "haze-2026-12"
    # the weather check's measured error, (sensor, weather, % failed), of every checked cell; empty: the
    # floor rule (INFORMATIVE_MARGIN_PP) decides, as in the 8-seed run
    weather_check: tuple[tuple[str, str, float], ...] = ()
    # added 2026-12-17: (sensor, preset) pairs, the net of that sensor's every policy (the robots' own,
    # FedAvg's, the oracle's, the cloud's guide and so the transferred ones) where it differs from preset
    sensor_presets: tuple[tuple[str, str], ...] = ()
    # added 2026-12-17: times a cloud scene with an obstacle ahead (its segmentation capture) enters each
    # epoch of a guide's training (fil.guide.obstacle_repeats; the cloud's FIL_GUIDE_OBSTACLE_REPEAT)
    guide_obstacle_repeat: int = 1
    # added 2026-12-22 (issue 35, the test bed): "draws" gives every seed a fleet of its own on worlds drawn
    # from the prior (sim.prior): each sensor's robots at home in one narrow draw (the slices rotating over
    # sensors and seeds), the cloud's scenes on ``cloud_draws`` draws, each split driven on ``eval_draws``
    # fresh draws of its range (one track each); ``robots``, ``scene_families``, ``heldout`` and
    # ``validation`` are then unused. "named" is every run before it.
    worlds: str = "named"
    cloud_draws: int = 40
    eval_draws: int = 6
    # the label oracle: a guide trained exactly as FIL's, on the same cloud scenes, with the expert's labels
    # (what FIL would give with perfect fusion); the cloud's scenes are then captured labelled, and the
    # labels are read only for this reference and for the labels' error by scene kind
    label_oracle: bool = False
    # (sensor, epochs) pairs: that sensor's local and FedAvg epochs where they differ from ``epochs``
    sensor_epochs: tuple[tuple[str, int], ...] = ()
    # added 2026-12-22: the cloud's scenes are captured every ``scene_stride`` steps of the car (sim.collect's
    # stride): the same number of scenes spread over that many times the road, so more distinct obstacles
    scene_stride: int = 1
    workers: int = 2  # processes
    keep_data: bool = False
    # a run option, not part of the design (left out of the digest, so a later full part in the same folder
    # reuses what it trained): train only what the test bed's gate reads (local policies, the label oracle,
    # the pooled-data oracle, every rule's labels scored by scene kind), no guides, FedAvg or transfers
    gate_only: bool = False
    extra: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:  # noqa: PLR0912, PLR0915 (one check per field, read top to bottom as the fields)
        if len(self.seeds) < 1 or len(set(self.seeds)) != len(self.seeds):
            raise ValueError("seeds must be distinct and at least one")
        if self.robots_per_sensor < 1 or not 1 <= self.eval_robots <= self.robots_per_sensor:
            raise ValueError("need robots_per_sensor >= 1 and 1 <= eval_robots <= robots_per_sensor")
        if self.worlds not in WORLDS:
            raise ValueError(f"unknown worlds {self.worlds!r}; valid: {', '.join(WORLDS)}")
        if self.gate_only and not self.label_oracle:
            raise ValueError("gate_only trains the gate's references: it needs label_oracle")
        if self.worlds == "draws":
            if not 1 <= self.cloud_draws <= MAX_DRAWS or not 1 <= self.eval_draws <= MAX_DRAWS:
                raise ValueError(f"cloud_draws and eval_draws must lie in [1, {MAX_DRAWS}]")
            if max(self.seeds) >= MAX_DRAW_SEED or min(self.seeds) < 0:
                raise ValueError(f"with drawn worlds the seeds must lie in [0, {MAX_DRAW_SEED})")
        for unseen in (self.heldout, self.validation):
            if unseen in self.scene_families or unseen in {f for _, f in self.robots}:
                raise ValueError(
                    f"the unseen family {unseen!r} (held-out or validation) must not be a robot's or the cloud's"
                )
        if self.heldout == self.validation:
            raise ValueError("the validation family must differ from the held-out test family")
        from sim.families import family_get, family_unseen  # noqa: PLC0415 (names only, no world)

        for fam in (*self.scene_families, *(f for _, f in self.robots)):
            family_get(fam)  # an unknown name or a malformed draw raises, naming the rule
            if fam.startswith("draw:") and (why := family_unseen(fam)):
                raise ValueError(f"{fam!r} is {why}: no robot may live there and the cloud may never hold it")
        if "median" not in self.rules:
            raise ValueError("the rules must include the paper's median")
        from fil.fusion import FUSION_RULE_NAMES  # noqa: PLC0415 (torch only when a config is checked)
        from fil.weighting import WEIGHTINGS  # noqa: PLC0415

        for rule in self.rules:
            if rule not in FUSION_RULE_NAMES:
                raise ValueError(f"unknown fusion rule {rule!r}; valid: {', '.join(FUSION_RULE_NAMES)}")
        if "median" not in self.transfers:
            raise ValueError("the transfers must include the paper's (median, head only)")
        for t in self.transfers:
            if t not in TRANSFER_NAMES:
                raise ValueError(f"unknown transfer {t!r}; valid: {', '.join(TRANSFER_NAMES)}")
            if TRANSFER_NAMES[t][0] not in self.rules:
                raise ValueError(f"the transfer {t!r} needs the {TRANSFER_NAMES[t][0]!r} guides: add it to the rules")
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"unknown weighting {self.weighting!r}; valid: {', '.join(WEIGHTINGS)}")
        if self.robot_tracks > 1 and (self.robot_tracks > 50 or self.robots_per_sensor > 2):
            raise ValueError("robots with several tracks: at most 50 tracks each and 2 robots a sensor (their tracks)")
        if self.robot_tracks < 1 or self.frames < self.robot_tracks or self.scene_tracks < 1:
            raise ValueError("robot_tracks and scene_tracks must be at least 1, and frames at least robot_tracks")
        if self.scene_stride < 1:
            raise ValueError("scene_stride must be at least 1 (1: a scene every step of the car)")
        if not 0.0 <= self.scene_weather_share < 1.0:
            raise ValueError("scene_weather_share must lie in [0, 1)")
        if "normal" not in self.weathers:
            raise ValueError("the weathers must include normal (Table 1 is in normal weather)")
        for sensor, e in ((None, self.epochs), *self.sensor_epochs):
            if (sensor is not None and sensor not in SENSORS) or not isinstance(e, int) or e < 1:
                raise ValueError(f"a sensor's epochs are a (sensor, epochs >= 1) pair; got {(sensor, e)!r}")
            if e % self.fedavg_local_epochs:
                raise ValueError("epochs must be a multiple of fedavg_local_epochs (FedAvg gets the same epochs)")
        for cell in self.weather_check:
            if len(cell) != 3 or cell[0] not in SENSORS or cell[1] not in WEATHERS or not 0 <= cell[2] <= 100:
                raise ValueError(f"a weather check cell is (sensor, weather, % failed); got {cell!r}")
        for s, _ in self.robots:
            if s not in SENSORS:
                raise ValueError(f"unknown sensor {s!r}; valid: {', '.join(SENSORS)}")
        from fil.presets import PRESET_NAMES  # noqa: PLC0415

        for cell in ((None, self.preset), *self.sensor_presets):
            if len(cell) != 2 or (cell[0] is not None and cell[0] not in SENSORS) or cell[1] not in PRESET_NAMES:
                raise ValueError(
                    f"a preset is one of {', '.join(PRESET_NAMES)}, a sensor's a (sensor, preset) pair; got {cell!r}"
                )
        if self.guide_obstacle_repeat < 1:
            raise ValueError("guide_obstacle_repeat must be at least 1 (1: every scene once)")
        if len({s for s, _ in self.sensor_presets}) != len(self.sensor_presets):
            raise ValueError("sensor_presets names a sensor twice")

    def robots_of(self, seed: int) -> tuple[tuple[str, str], ...]:
        """(sensor, home family) of ``seed``'s robots: ``robots``, or with drawn worlds each sensor's home
        draw of the ``home-narrow`` range, sensor i of seed s in slice (i + s) mod 3, so that every seed's
        fleet covers the three slices and every sensor meets each over the seeds."""
        if self.worlds == "named":
            return self.robots
        from sim.prior import narrow_home  # noqa: PLC0415

        return tuple((sensor, narrow_home(seed, i)) for i, sensor in enumerate(self.sensors))

    def scene_families_of(self, seed: int) -> tuple[str, ...]:
        """The families of ``seed``'s cloud scene database: ``scene_families``, or ``cloud_draws`` draws of
        the cloud range, fresh for every seed."""
        if self.worlds == "named":
            return self.scene_families
        from sim.prior import draw_name, draw_seeds  # noqa: PLC0415

        return tuple(draw_name(s) for s in draw_seeds("cloud", self.cloud_draws, MAX_DRAWS * seed))

    def eval_worlds(self, split: str, seed: int) -> tuple[tuple[str, int], ...]:
        """(family, track seed) of every world ``seed``'s policies drive on ``split``: with drawn worlds
        ``eval_draws`` fresh draws of the split's range, each on its own track (the track seed is the draw's
        seed, so a world names its challenges); with named ones () (``eval_family`` and the tracks)."""
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")
        if self.worlds == "named":
            return ()
        from sim.prior import draw_name, draw_seeds  # noqa: PLC0415

        return tuple((draw_name(s), s) for s in draw_seeds(split, self.eval_draws, MAX_DRAWS * seed))

    def epochs_of(self, sensor: str) -> int:
        """The local (and FedAvg) epochs of ``sensor``'s policies: its entry in sensor_epochs, else epochs."""
        return dict(self.sensor_epochs).get(sensor, self.epochs)

    def preset_of(self, sensor: str) -> str:
        """The preset of ``sensor``'s policies: its entry in sensor_presets, else preset."""
        return dict(self.sensor_presets).get(sensor, self.preset)

    def frame_sizes(self) -> tuple[tuple[str, int], ...]:
        """(sensor, pixels) of every sensor whose preset takes frames other than the cameras' default: the
        robots' data and the cloud's scenes capture that sensor at its preset's size (sim.collect's sizes)."""
        from fil.presets import FRAME_SIZE, preset_get  # noqa: PLC0415

        sizes = ((s, preset_get(self.preset_of(s)).image_size) for s in self.sensors)
        return tuple((s, px) for s, px in sizes if px != FRAME_SIZE)

    @property
    def sensors(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(s for s, _ in self.robots))

    def eval_family(self, split: str) -> str:
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")
        if self.worlds == "draws":
            return f"draws of the {split} range"
        return self.heldout if split == "test" else self.validation

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("extra")
        d.pop("workers")
        d.pop("keep_data")
        d.pop("gate_only")
        return d

    def digest(self) -> str:
        """What a seed's results depend on: everything but the seeds, so runs in parts share a folder.
        Fields added after a run began are left out while at their defaults, so older runs stay readable."""
        d = self.to_dict()
        d.pop("seeds")
        for k, v in ADDED_DEFAULTS.items():
            if json.loads(json.dumps(d.get(k))) == v:
                d.pop(k)
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


ADDED_DEFAULTS = {
    "robot_tracks": 1,
    "weighting": "none",
    "scene_tracks": 1,
    "scene_weather_share": 0.0,
    "transfers": ["median", "median-block", "mean"],
    "own_family": False,
    "weather_model": "haze-2026-12",
    "weather_check": [],
    "sensor_presets": [],
    "guide_obstacle_repeat": 1,
    "worlds": "named",
    "cloud_draws": 40,
    "eval_draws": 6,
    "label_oracle": False,
    "sensor_epochs": [],
    "scene_stride": 1,
}

# The weather check of 2026-12-16 (reports/weather: `fil-experiment weather`, 2 seeds, validation family,
# severity 0.6): % of challenges failed by a policy trained on 8,000 frames of each weather, driven in it.
WEATHER_CHECK_2026_12_16: tuple[tuple[str, str, float], ...] = (
    ("rgb", "rain", 19.9),
    ("depth", "rain", 33.2),
    ("segmentation", "rain", 3.3),
    ("rgb", "snow", 17.5),
    ("depth", "snow", 32.8),
    ("segmentation", "snow", 4.1),
    ("rgb", "fog", 17.5),
    ("depth", "fog", 12.7),
    ("segmentation", "fog", 5.0),
    ("rgb", "dust", 18.3),
    ("depth", "dust", 8.4),
    ("segmentation", "dust", 5.0),
)

# issue 13's parts, as chosen: the robots' recipe on the validation family (reports/imitation: 24,000
# frames over twelve tracks of the robot's family, 6 epochs, no loss weighting), the cloud's database as the
# paper's (four tracks a family, 40% in graded bad weather), the competence-aware rules and every transfer
# depth, and the own-family row. The oracle sees 6x the frames per epoch, so it gets 2 epochs (the same
# updates as a robot's 12); FedAvg gets the robots' 6 epochs as 3 rounds of 2.
COMPETENT = {
    "frames": 24000,
    "robot_tracks": 12,
    "epochs": 6,
    "oracle_epochs": 2,
    "transfer_epochs": 6,
    "scene_tracks": 4,
    "scene_weather_share": 0.4,
    "rules": ("median", "sensor_median", "error_weighted"),
    "transfers": ("median", "median-block", "median-all", "sensor_median", "error_weighted"),
    "own_family": True,
    "weather_model": WEATHER_MODEL,
    "weather_check": WEATHER_CHECK_2026_12_16,
}

# the full run of reports/full-fine (2026-12-17b): the 3x database, the guides' obstacle sampling, rgb's `fine`
# at 64x64, the median alone with every transfer depth; `full` is it with rgb's `fine96` on 96x96 frames
FULL_2026_12_17B = {
    **COMPETENT,
    "scene_frames": 2400,
    "scene_tracks": 12,
    "guide_obstacle_repeat": 4,
    "sensor_presets": (("rgb", "fine"),),
    "rules": ("median",),
    "transfers": ("median", "median-block", "median-all"),
}

SIZES: dict[str, ExperimentConfig] = {
    # the next full run: the paper's experiment over 8 seeds with competent robots, the cloud's weather and
    # its database three times as large as in the run of 2026-12-16 (2,400 scenes a family over 12 tracks:
    # the guides' study on the validation family, reports/guides), and its guides trained with the scenes
    # that show an obstacle ahead four times an epoch (the same study, 2026-12-17), and rgb's robots (so its
    # guide and transfers) with `fine96`, the stride-1 `fine` on 96x96 frames (the imitation study of input
    # size, reports/imitation-size): rgb's frames, the robots' and the cloud's, are captured at 96, depth's and
    # segmentation's at 64 (ExperimentConfig.frame_sizes); run it in parts. The paper's median alone
    # labels: on the validation family no rule the cloud has labels the avoidance frames better (median
    # 0.0797, sensor_median 0.0829, error_weighted 0.0949: the guides' study's rules table), and the other
    # rules' guides, transfers and evaluations took about 3,100 of a seed's 7,100 core-seconds in
    # full-2026-12-17. Every transfer depth of the median's guide stays (issue 13's item 5).
    "full": ExperimentConfig(**{**FULL_2026_12_17B, "sensor_presets": (("rgb", "fine96"),)}),
    # the run of reports/full-fine (2026-12-17, 4 seeds): full with rgb's `fine` at 64x64
    "full-2026-12-17b": ExperimentConfig(**FULL_2026_12_17B),
    # the full run of 2026-12-17 (reports/full, 4 seeds): the 3x database, every scene once an epoch
    "full-2026-12-17": ExperimentConfig(**{**COMPETENT, "scene_frames": 2400, "scene_tracks": 12}),
    # the full run of 2026-12-16 (reports/fil, 4 seeds): the cloud's database 800 scenes a family over 4 tracks
    "full-2026-12-16": ExperimentConfig(**COMPETENT),
    # the 8-seed run reported in reports/paper (2026-12-15/16): robots on one track, 2,000 frames, 30 epochs;
    # the cloud's scenes one track a family in normal weather; median and mean
    "paper-2026-12": ExperimentConfig(),
    # the 8-seed run's experiment, smaller: 15.7 minutes here on 2026-12-16 (target 15; two starts instead of
    # three also took 15.7, so the starts stay). (A small form of full with every rule and
    # transfer depth took 9 minutes to train its first two seeds alone, so it would not fit: smoke is the
    # small form of full.)
    "quick": ExperimentConfig(
        weather_model=WEATHER_MODEL,  # a rerun in this checkout's world
        seeds=(1, 2, 3),
        frames=800,
        scene_frames=300,
        audit_frames=100,
        eval_tracks=1,
        eval_robots=1,
        epochs=12,
        oracle_epochs=6,
        guide_epochs=6,
        transfer_epochs=8,
    ),
    # the smallest real run, for CI: checks the pipeline and the report's structure, not the claims
    "smoke": ExperimentConfig(
        seeds=(1, 2),
        frames=500,
        scene_frames=80,
        audit_frames=40,
        weathers=("normal", "fog"),
        eval_tracks=1,
        # 250 m still holds obstacles, turns and straights on each seed's track (400 until 2026-12-24, when
        # the smoke run was the suite's longest test)
        eval_track_length=250.0,
        eval_starts=1,
        eval_robots=1,
        epochs=2,
        oracle_epochs=2,
        guide_epochs=2,
        transfer_epochs=2,
        fedavg_local_epochs=1,
        # every part of the pipeline, small: several tracks per robot and per scene family, weather in the
        # cloud's scenes, every fusion rule and transfer depth, the own-family row
        robot_tracks=2,
        weighting="steer",
        scene_tracks=2,
        scene_weather_share=0.25,
        rules=("median", "mean", "sensor_median", "error_weighted", "ood_error_weighted"),
        transfers=("median", "median-block", "median-all", "mean", "sensor_median", "error_weighted"),
        own_family=True,
        weather_model=WEATHER_MODEL,
        weather_check=WEATHER_CHECK_2026_12_16,  # so that the guides' study has weathers a sensor cannot see
        guide_obstacle_repeat=4,
    ),
}


# the test bed (issue 35): every seed a fleet of its own on drawn worlds, each sensor's two robots at home
# in one narrow draw (8,000 frames over four tracks of it), the cloud's 40 draws x 400 scenes (a quarter in
# graded bad weather, captured labelled for the label oracle only), the median's guides and their head-only
# and every-layer transfers, FedAvg, the pooled-data oracle and the label oracle, driven on six fresh draws
# of the split's range. Every net `fast` at first (rgb's `fine` trained at ~100 samples/s a process on this
# machine on 2026-12-21); its gate is checked on validation draws in normal weather (reports/testbed-gate).
TESTBED = {
    "worlds": "draws",
    "cloud_draws": 40,
    "eval_draws": 6,
    "label_oracle": True,
    "frames": 8000,
    "robot_tracks": 4,
    "epochs": 6,
    "oracle_epochs": 2,
    "guide_epochs": 6,
    "transfer_epochs": 6,
    "scene_frames": 400,
    "scene_tracks": 1,
    "scene_weather_share": 0.25,
    "audit_frames": 0,
    "guide_obstacle_repeat": 4,
    "rules": ("median",),
    "transfers": ("median", "median-all"),
    "weathers": ("normal",),
    "eval_track_length": 400.0,
    "eval_starts": 2,
    "eval_robots": 2,
    "own_family": True,
    "weather_model": WEATHER_MODEL,
}
# the first gate (reports/testbed-gate, 2026-12-21, 2 seeds): rgb's label oracle hit 95% of the validation
# draws' obstacles with `fast`, and depth's robots failed 42.6% of the challenges at home (their validation
# error still falling fast at the sixth epoch); so rgb takes `fine` (its stride-1 stem: the imitation study
# had found it halves the obstacles hit) and depth's robots 12 epochs (reports/testbed-gate-2)
SIZES["testbed-2026-12-21"] = ExperimentConfig(**{**TESTBED, "seeds": (1, 2)})
TESTBED = {**TESTBED, "sensor_presets": (("rgb", "fine"),), "sensor_epochs": (("depth", 12),)}
SIZES["testbed-2026-12-21b"] = ExperimentConfig(**{**TESTBED, "seeds": (1, 2, 3, 4, 5, 6)})
# the test bed's smallest real form, for CI: every step and the gate report, not the claims
SIZES["testbed-smoke"] = ExperimentConfig(
    **{
        **TESTBED,
        "seeds": (1,),
        "cloud_draws": 3,
        "eval_draws": 2,
        "frames": 400,
        "robot_tracks": 2,
        "epochs": 2,
        "oracle_epochs": 1,
        "guide_epochs": 1,
        "transfer_epochs": 1,
        "fedavg_local_epochs": 1,
        "scene_frames": 60,
        "eval_track_length": 250.0,
        "eval_starts": 1,
        "eval_robots": 1,
        "sensor_epochs": (("depth", 4),),
    }
)
# the second gate (reports/testbed-gate-2, 2026-12-21, 2 seeds) missed for rgb and depth: rgb's label
# oracle (`fine` at 64x64) hit 69.5% of the validation draws' obstacles though it took every turn, and
# depth's label oracle hit 12.9% of them against its robots' 22.2%, 6.0 points of headroom in all. Both
# references fail on the scenes with an obstacle ahead, so the third gate widens what the cloud's
# database holds of them, 800 scenes a draw (twice as many, the same 40 draws), and gives rgb the input
# size the imitation study found halves the obstacles hit (`fine96`, 96x96 frames; reports/imitation-size).
# Chosen on the second gate's validation figures only (reports/testbed-gate-3).
TESTBED = {**TESTBED, "sensor_presets": (("rgb", "fine96"),), "scene_frames": 800}
SIZES["testbed-2026-12-22"] = ExperimentConfig(**{**TESTBED, "seeds": (1, 2, 3, 4, 5, 6)})
# the third gate (reports/testbed-gate-3, 2026-12-22, 2 seeds) missed for rgb and depth again, and again on
# the obstacles: rgb's label oracle took every turn and straight but hit 54.6% of the obstacles, depth's
# 25.2% (its robots 16.1%). A draw's 800 scenes were three or four episodes on one track, some ten obstacle
# encounters a draw; capturing a scene every third step of the car spreads the same 800 scenes over the
# whole track, some 25 encounters a draw (measured on three cloud draws), at the same training cost. The
# robots, their frames and the pooled-data oracle are unchanged (reports/testbed-gate-4 reuses them).
TESTBED = {**TESTBED, "scene_stride": 3}
SIZES["testbed"] = ExperimentConfig(**{**TESTBED, "seeds": (1, 2, 3, 4, 5, 6)})


def config_for(size: str, **overrides: object) -> ExperimentConfig:
    if size not in SIZES:
        raise ValueError(f"unknown size {size!r}; valid: {', '.join(SIZES)}")
    return replace(SIZES[size], **{k: v for k, v in overrides.items() if v is not None})
