"""The robot's two ways of taking part: offline FIL (four steps) and online FIL (the paper's Algorithm 1)."""

from __future__ import annotations

import json
import math
import time

import torch

from fil.policy import PolicyNet, policy_build
from fil.runtime import policy_save
from fil.train import train_bc
from fil.transfer import transfer
from fil.wire import policy_encode
from robot_client.errors import Pending, RobotUsageError
from robot_client.http import CloudUnreachable, NoGuideYet
from robot_client.robot import Robot


def run_offline(robot: Robot, wait_s: float = 1800, evaluate: bool = True) -> dict:
    """Collect, train, upload, wait for a published round with our upload, fetch the guide, transfer, evaluate."""
    robot.collect()
    general = robot.train()
    body = robot.upload("general")
    if body is None:
        raise Pending("the upload is in the outbox; run again when the cloud is reachable")
    rid = robot.wait_for_round(body["id"], timeout=wait_s)
    robot.fetch_guide(rid)
    tuned = robot.transfer()
    out = {
        "upload": body["id"],
        "round": rid,
        "general_val_mae": general.best_val_mae,
        "transferred_val_mae": tuned.best_val_mae,
        "guide_val_mae_as_received": tuned.history[0].val_mae,
    }
    if evaluate:
        for name in ("general", "transferred"):
            out[f"{name}_eval"] = robot.evaluate(name)
    (robot.home / "history" / "run-offline.json").write_text(json.dumps(out, indent=2))
    robot.log(f"run: general {out['general_val_mae']:.4f}, transferred {out['transferred_val_mae']:.4f} val MAE")
    return out


def _upload_now(robot: Robot, model: PolicyNet, val_mae: float, epoch: int) -> dict:
    """Algorithm 1's upload: the parameters into the outbox, the outbox sent (what cannot be delivered waits)."""
    robot.outbox.add(
        policy_encode(robot.as_uploaded(model)),
        sensor=robot.cfg.sensor,
        preset=robot.cfg.preset,
        metrics={"val_mae": val_mae, "epoch": float(epoch)},
    )
    sent = robot.outbox.flush(robot.client(), log=robot.log)
    return {"epoch": epoch, "event": "upload", "delivered": [b["id"] for b in sent]}


def run_online(robot: Robot, every: int, epochs: int, wait_guide_s: float = 0.0) -> dict:
    """Algorithm 1: train; every ``every`` epochs upload the parameters; whenever the cloud has published a
    newer guide, transfer onto it and go on training from there. With ``wait_guide_s``, a robot that has
    not received any guide by the end waits up to that long for one and transfers onto it."""
    if every < 1 or epochs < every:
        raise RobotUsageError("--every must be at least 1 and at most --epochs")
    torch.set_num_threads(robot.cfg.threads)
    robot.collect()
    train, val, k = robot.sources()
    model = policy_build(robot.cfg.sensor, robot.cfg.preset, k, seed=robot.cfg.seed)
    curve: list[dict] = []
    events: list[dict] = []
    last_round = robot.state().guide_round

    def newer_guide() -> dict | None:
        nonlocal last_round
        try:
            meta = robot.client().guide_meta(robot.cfg.sensor)
        except NoGuideYet:
            return None
        except CloudUnreachable as e:  # keep training; the outbox holds the uploads until it is back
            robot.log(f"online: {e}")
            return None
        if last_round is not None and meta["round"] <= last_round:
            return None
        refusal = robot.degraded_refusal(meta)
        if refusal:  # told once per round; training goes on from the robot's own policy
            last_round = meta["round"]
            events.append({"epoch": len(curve), "event": "refused_degraded", "round": meta["round"]})
            robot.log(f"online: {refusal}")
            return None
        return meta

    def move_onto(meta: dict, n: int) -> PolicyNet:
        nonlocal last_round
        robot.fetch_guide(meta["round"])
        last_round = meta["round"]
        tuned, tres = transfer(robot.load("guide"), train, val, robot.cfg.train_config(n), progress=True)
        curve.extend({"epoch": len(curve) + r.epoch, "val_mae": r.val_mae} for r in tres.train.history[1:])
        got, best = tres.train.history[0].val_mae, tres.train.best_val_mae
        events.append({"epoch": len(curve), "event": "transfer", "round": meta["round"], "val_mae_as_received": got})
        robot.log(f"online: moved onto the round {meta['round']} guide (val MAE {got:.4f} as received -> {best:.4f})")
        return tuned

    for chunk in range(math.ceil(epochs / every)):
        n = min(every, epochs - chunk * every)
        res = train_bc(model, train, val, robot.cfg.train_config(n), desc=f"{robot.cfg.sensor} online", progress=True)
        start = len(curve)
        curve += [{"epoch": start + r.epoch, "val_mae": r.val_mae} for r in res.history[1:]]
        events.append(_upload_now(robot, model, float(res.best_val_mae), len(curve)))
        meta = newer_guide()
        if meta is not None:
            model = move_onto(meta, n)
    deadline = time.time() + wait_guide_s
    while not any(e["event"] == "transfer" for e in events) and time.time() < deadline:
        meta = newer_guide()
        if meta is not None:
            model = move_onto(meta, every)
            break
        robot.outbox.flush(robot.client(), log=robot.log)
        time.sleep(1.0)
    return _online_done(robot, model, {"curve": curve, "events": events, "every": every, "epochs": epochs})


def _online_done(robot: Robot, model: PolicyNet, record: dict) -> dict:
    """The online policy and its record (the validation curve, every upload and transfer) kept."""
    policy_save(model, robot.model_path("online"))
    (robot.home / "history" / "online.json").write_text(json.dumps(record, indent=2))
    return record
