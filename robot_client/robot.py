"""A robot of the paper: private demonstrations, local BC, uploads, guides, layer transfer, Algorithm 1.

Everything the robot keeps lives under its home folder:

    data/<family>-<seed>/   its demonstrations (fil dataset format); these files never leave the robot
    models/                 general.safetensors, guide.safetensors (+ guide-round<N>), transferred.safetensors
    history/                training histories (JSON) of general, transfer and online runs
    outbox/                 uploads waiting for the cloud
    state.json              the guide it has (round, sha256, ETag) and its uploads
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from fil.dataset import ShardDataset
from fil.faults import DATA_FAULTS, fault_apply, fault_check, fault_train
from fil.ood import FeatureStats, feature_stats_compute
from fil.policy import PolicyNet, policy_build, policy_describe
from fil.presets import FRAME_SIZE, preset_get
from fil.runtime import SteeringPolicy, policy_load, policy_save
from fil.sources import DatasetSource
from fil.train import TrainConfig, TrainResult, mean_baseline_mae, train_bc
from fil.transfer import transfer
from fil.wire import policy_encode
from robot_client.errors import GuideRefused, MissingStep, NeedsCloud, Pending, RoundEnded
from robot_client.http import CloudClient
from robot_client.outbox import Outbox
from sim.families import family_slug  # names only: no world is built by importing it

MODELS = ("general", "guide", "transferred", "online")


@dataclass(frozen=True)
class RobotConfig:
    home: Path
    sensor: str
    family: str
    server_url: str | None = None
    token: str | None = None
    ca_bundle: str | None = None  # PEM CAs the cloud's TLS certificate is checked against (None: the system's)
    seeds: tuple[int, ...] = (1,)
    frames: int = 3000  # demonstrations per seed
    preset: str = "fast"
    epochs: int = 15
    transfer_epochs: int = 10
    lr: float = 1e-3
    l2: float = 1e-5
    seed: int = 0
    threads: int = 2
    val_fraction: float = 0.2
    weighting: str = "none"  # sample weights of the BC loss (fil.weighting): none, or steer
    accept_degraded: bool = False  # move onto a guide of a degraded round (the cloud says why it is degraded)
    # a faulty or adversarial robot (fil.faults.FAULTS), for robustness experiments and the demo: it keeps
    # its honest policy for itself and uploads the faulty one, reporting the honest one's validation error
    fault: str | None = None

    def __post_init__(self) -> None:
        if self.fault is not None:
            fault_check(self.fault)

    def train_config(self, epochs: int | None = None) -> TrainConfig:
        n = epochs or self.epochs
        return TrainConfig(
            epochs=n,
            lr=self.lr,
            l2=self.l2,
            seed=self.seed,
            threads=self.threads,
            patience=max(5, n),
            weighting=self.weighting,
        )


@dataclass
class RobotState:
    guide_round: int | None = None
    guide_sha256: str | None = None
    uploads: list[int] = field(default_factory=list)


_LOG = logging.getLogger(__name__)


class Robot:
    def __init__(self, cfg: RobotConfig, log: Callable[[str], None] | None = None) -> None:
        """``log`` gets each line of what the robot does; by default the ``robot_client.robot`` logger
        (at INFO) does, which ``fil-robot`` configures."""
        self.cfg, self.log = cfg, log or _LOG.info
        self.home = Path(cfg.home)
        for d in ("data", "models", "history"):
            (self.home / d).mkdir(parents=True, exist_ok=True)
        self.outbox = Outbox(self.home / "outbox")

    # ---- state ---------------------------------------------------------------------------------------
    @property
    def _state_path(self) -> Path:
        return self.home / "state.json"

    def state(self) -> RobotState:
        if self._state_path.exists():
            return RobotState(**json.loads(self._state_path.read_text()))
        return RobotState()

    def _save_state(self, st: RobotState) -> None:
        self._state_path.write_text(json.dumps(st.__dict__, indent=2))

    def client(self) -> CloudClient:
        if not self.cfg.server_url or not self.cfg.token:
            raise NeedsCloud("this needs the cloud: give --server and --token (or FIL_SERVER_URL, FIL_TOKEN)")
        return CloudClient(self.cfg.server_url, self.cfg.token, ca_bundle=self.cfg.ca_bundle)

    def model_path(self, name: str) -> Path:
        return self.home / "models" / f"{name}.safetensors"

    def load(self, name: str) -> PolicyNet:
        path = self.model_path(name)
        if not path.exists():
            raise MissingStep(f"no {name} policy at {path}; run the step that makes it first")
        return policy_load(path, expected_sensor=self.cfg.sensor)

    # ---- private data --------------------------------------------------------------------------------
    @property
    def frame_size(self) -> int:
        """The square size of this robot's frames: its preset's input size."""
        return preset_get(self.cfg.preset).image_size

    def data_folders(self) -> list[Path]:
        # frames of another size than the cameras' default get folders of their own: a robot that changes
        # to a preset of another size collects afresh instead of training on frames its net cannot take
        px = "" if self.frame_size == FRAME_SIZE else f"-{self.frame_size}px"
        return [self.home / "data" / f"{family_slug(self.cfg.family)}-{s}{px}" for s in self.cfg.seeds]

    def collect(self, progress: bool = True) -> list[dict]:
        from sim.collect import CollectConfig, collect  # noqa: PLC0415 (only collecting needs the world)

        out = []
        for folder, seed in zip(self.data_folders(), self.cfg.seeds, strict=True):
            if (folder / "meta.json").exists():
                self.log(f"collect: {folder} exists, kept")
                continue
            sizes = ((self.cfg.sensor, self.frame_size),)
            cfg = CollectConfig(self.cfg.family, seed, self.cfg.frames, sensors=(self.cfg.sensor,), sizes=sizes)
            stats = collect(cfg, folder, progress=progress)
            self.log(f"collect: {stats.frames} {self.cfg.sensor} frames of {self.cfg.family} seed {seed} -> {folder}")
            out.append({"folder": str(folder), "frames": stats.frames, "episodes": stats.episodes})
        return out

    def sources(self) -> tuple[DatasetSource, DatasetSource | None, int]:
        missing = [f for f in self.data_folders() if not (f / "meta.json").exists()]
        if missing:
            raise MissingStep(f"no demonstrations in {missing[0]}; run 'fil-robot collect' first")
        ds = ShardDataset(self.data_folders(), [self.cfg.sensor])
        train, val = ds.split(self.cfg.val_fraction, seed=self.cfg.seed)
        if not len(val):
            self.log("warning: one episode only, so no validation split: training without early stopping on it")
            return DatasetSource(train, self.cfg.sensor), None, ds.num_classes
        return DatasetSource(train, self.cfg.sensor), DatasetSource(val, self.cfg.sensor), ds.num_classes

    def _history(self, name: str, result: TrainResult, **extra: object) -> Path:
        path = self.home / "history" / f"{name}.json"
        path.write_text(json.dumps({**result.to_dict(), **extra}, indent=2))
        return path

    # ---- learning ------------------------------------------------------------------------------------
    def train(self, epochs: int | None = None) -> TrainResult:
        """BC from scratch: the robot's general policy."""
        torch.set_num_threads(self.cfg.threads)
        train, val, k = self.sources()
        model = policy_build(self.cfg.sensor, self.cfg.preset, k, seed=self.cfg.seed)
        self.log(policy_describe(model))
        res = train_bc(model, train, val, self.cfg.train_config(epochs), desc=f"{self.cfg.sensor} general")
        sha = policy_save(model, self.model_path("general"))
        self.save_feature_stats(model, "general")
        base = mean_baseline_mae(train, val) if val is not None else float("nan")
        self._history("general", res, mean_baseline_mae=base, sha256=sha)
        self.log(
            f"train: best validation MAE {res.best_val_mae:.4f} (predicting the mean: {base:.4f}) -> "
            f"{self.model_path('general')}"
        )
        return res

    def feature_stats_path(self, name: str) -> Path:
        return self.home / "models" / f"{name}.features.json"

    def feature_stats(self, model: PolicyNet) -> FeatureStats:
        """The statistics of ``model``'s features on this robot's own frames (fil.ood)."""
        torch.set_num_threads(self.cfg.threads)
        ds = ShardDataset(self.data_folders(), [self.cfg.sensor])
        return feature_stats_compute(model, ds, seed=self.cfg.seed)

    def save_feature_stats(self, model: PolicyNet, name: str) -> Path | None:
        """Keep the statistics beside the model; the upload carries them to the cloud. A model whose
        features have none (every unit constant) is kept without: its uploads go without them."""
        path = self.feature_stats_path(name)
        path.unlink(missing_ok=True)  # never the statistics of an earlier model
        try:
            stats = self.feature_stats(model)
        except ValueError as e:
            self.log(f"train: no feature statistics for this model ({e}); its uploads carry none")
            return None
        path.write_text(json.dumps(stats.to_json()))
        return path

    def transfer(
        self, epochs: int | None = None, unfreeze_last_block: bool = False, layers: str = "head"
    ) -> TrainResult:
        """Layer transfer of the guide onto the private data: the head (the paper's; frozen features,
        cached), the last block too, or all layers (features at a smaller learning rate)."""
        torch.set_num_threads(self.cfg.threads)
        guide = self.load("guide")
        train, val, _ = self.sources()
        cfg = self.cfg.train_config(epochs or self.cfg.transfer_epochs)
        model, res = transfer(guide, train, val, cfg, layers="block" if unfreeze_last_block else layers)
        sha = policy_save(model, self.model_path("transferred"))
        st = self.state()
        # the transferred model's record: which guide, how deep the fine-tuning went
        self._history(
            "transfer",
            res.train,
            sha256=sha,
            guide_round=st.guide_round,
            guide_sha256=st.guide_sha256,
            cache_s=res.cache_s,
            layers=res.layers,
            feature_lr_scale=res.feature_lr_scale,
            unfrozen_last_block=res.unfrozen_last_block,
            weighting=self.cfg.weighting,
        )
        h = res.train.history
        self.log(
            f"transfer: validation MAE {h[0].val_mae:.4f} as received -> {res.train.best_val_mae:.4f} "
            f"({res.trainable_params:,} parameters trained) -> {self.model_path('transferred')}"
        )
        return res.train

    def as_uploaded(self, model: PolicyNet) -> PolicyNet:
        """What this robot sends for ``model``: the model itself, or, for a faulty robot, its fault
        (a data fault is trained once per model on the robot's own frames, with its own recipe)."""
        kind = self.cfg.fault
        if kind is None:
            return model
        if kind not in DATA_FAULTS:
            return fault_apply(model, kind, seed=self.cfg.seed)
        torch.set_num_threads(self.cfg.threads)
        faulty, _ = fault_train(
            kind,
            model,
            self.data_folders(),
            self.cfg.train_config(),
            val_fraction=self.cfg.val_fraction,
            split_seed=self.cfg.seed,
            init_seed=self.cfg.seed,
        )
        return faulty

    # ---- the cloud -----------------------------------------------------------------------------------
    def upload(self, name: str = "general", metrics: dict[str, float] | None = None) -> dict | None:
        """Send a policy's parameters (nothing else). Undeliverable uploads wait in the outbox."""
        model = self.load(name)
        if self.cfg.fault:
            self.log(f"upload: this robot is faulty ({self.cfg.fault}): it sends that, not its {name} policy")
        sent = self.as_uploaded(model)
        data = policy_encode(sent)
        if metrics is None:
            hist = self.home / "history" / f"{name}.json"
            best = json.loads(hist.read_text()).get("best_val_mae") if hist.exists() else None
            metrics = {"val_mae": float(best)} if best is not None else {}
        pending = self.outbox.add(
            data,
            sensor=self.cfg.sensor,
            preset=model.preset.name,
            metrics=metrics,
            feature_stats=self._upload_stats(name, sent),
        )
        sent = self.outbox.flush(self.client(), log=self.log)  # an unreachable cloud leaves it waiting
        mine = [b for b in sent if b.get("idempotency_key") == pending.key]
        if not mine:
            self.log(
                f"upload: the cloud could not be reached; the upload waits in {self.outbox.folder} "
                f"(key {pending.key}) and is sent with the next upload or 'fil-robot outbox'"
            )
            return None
        body = mine[0]
        st = self.state()
        st.uploads.append(body["id"])
        self._save_state(st)
        rounds = body.get("rounds") or []
        self.log(
            f"upload: {name} policy sent as upload {body['id']} (sha256 {body['sha256'][:12]}); "
            f"{'round ' + ', '.join(map(str, rounds)) if rounds else 'not in a round yet'}"
        )
        return body

    def _upload_stats(self, name: str, sent: PolicyNet) -> dict | None:
        """The feature statistics of the model sent: kept from training, or (for a faulty robot, which
        sends something else) of what it sends; None if its frames are gone."""
        path = self.feature_stats_path(name)
        if self.cfg.fault is None and path.exists():
            return json.loads(path.read_text())
        if not all((f / "meta.json").exists() for f in self.data_folders()):
            return None
        try:
            return self.feature_stats(sent).to_json()
        except ValueError as e:  # a model whose features are all constant has no statistics to send
            self.log(f"upload: no feature statistics for this model ({e})")
            return None

    def degraded_refusal(self, meta: dict) -> str | None:
        """Why this robot will not move onto the guide ``meta`` describes, or None (it is not degraded, or
        the robot was told to accept degraded guides)."""
        if not meta.get("degraded") or self.cfg.accept_degraded:
            return None
        why = meta.get("degraded_reason") or "no reason given"
        return (
            f"the {self.cfg.sensor} guide of round {meta['round']} is degraded: {why}. It was not taken; "
            "run with --accept-degraded (FIL_ACCEPT_DEGRADED=1) to move onto it anyway"
        )

    def fetch_guide(self, round_id: int | None = None) -> bool:
        """Get the newest guide for this sensor (or a round's); returns True if a new one was stored. A
        degraded guide is refused unless the robot accepts them (``accept_degraded``)."""
        meta = self.client().guide_meta(self.cfg.sensor, round_id)
        refusal = self.degraded_refusal(meta)
        if refusal:
            raise GuideRefused(refusal)
        if meta.get("degraded"):
            self.log(
                f"guide: round {meta['round']}'s guide is degraded ({meta.get('degraded_reason')}); "
                "taking it as told (--accept-degraded)"
            )
        st = self.state()
        etag = f'"{st.guide_sha256}"' if st.guide_sha256 and self.model_path("guide").exists() else None
        g = self.client().guide_fetch(self.cfg.sensor, round_id, etag=None if round_id else etag)
        if g.data is None:
            self.log(f"guide: the {self.cfg.sensor} guide of round {g.round} is unchanged (sha256 {g.sha256[:12]})")
            return False
        for name in ("guide", f"guide-round{g.round}"):
            self.model_path(name).write_bytes(g.data)
        st.guide_round, st.guide_sha256 = g.round, g.sha256
        self._save_state(st)
        self.log(
            f"guide: round {g.round} {self.cfg.sensor} guide verified (sha256 {g.sha256[:12]}) -> "
            f"{self.model_path('guide')}"
        )
        return True

    def wait_for_round(self, upload_id: int, timeout: float = 1800, poll: float = 2.0) -> int:
        """Block until a round that includes ``upload_id`` is published; return its id."""
        c = self.client()
        deadline, said = time.time() + timeout, ""
        while time.time() < deadline:
            rounds = c.upload_get(upload_id).get("rounds", [])
            for rid in sorted(rounds, reverse=True):
                r = c.round_get(rid)
                line = (
                    f"round {rid}: {r['state']} {r['progress'].get('stage', '')} {r['progress'].get('fraction', 0):.0%}"
                )
                if line != said:
                    self.log(f"wait: {line}")
                    said = line
                if r["state"] == "published":
                    return rid
                if r["state"] in ("failed", "degraded"):
                    raise RoundEnded(rid, r["state"], r["error"] if r["state"] == "failed" else r["degraded_reason"])
            if not rounds and said != "none":
                self.log("wait: upload not in a fusion round yet (an operator starts one, or the cloud's online mode)")
                said = "none"
            time.sleep(poll)
        raise Pending(f"no published round with upload {upload_id} after {timeout:.0f} s")

    # ---- evaluation ----------------------------------------------------------------------------------
    def evaluate(
        self,
        name: str,
        family: str | None = None,
        weather: str = "normal",
        severity: float = 0.6,
        seeds: tuple[int, ...] = (101, 102),
        starts: int = 3,
    ) -> dict:
        from sim.evaluate import evaluate_policy  # noqa: PLC0415

        torch.set_num_threads(self.cfg.threads)
        policy = SteeringPolicy(self.load(name), name=name)
        res = evaluate_policy(policy, family or self.cfg.family, list(seeds), weather, severity, starts, name=name)
        d = res.to_dict()
        (self.home / "history" / f"eval-{name}-{family_slug(family or self.cfg.family)}-{weather}.json").write_text(
            json.dumps(d, indent=2)
        )
        return d
