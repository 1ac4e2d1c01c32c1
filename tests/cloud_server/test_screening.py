"""Disagreement screening in a round (issue 16, item 4): each upload's score against the fused labels, shown
to staff; FIL_FUSION_SCREEN=exclude fuses again without the flagged upload, whose robot learns why."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from cloud_server.federation.models import RoundState
from cloud_server.federation.rounds import round_dir, round_start
from cloud_server.federation.services import upload_create
from cloud_server.federation.tasks import round_guide_run, round_label_run
from cloud_server.robots.services import robot_create
from fil.policy import policy_build
from fil.wire import policy_encode

from .conftest import client_for, model_bytes


def _steers_left(sensor: str) -> bytes:
    """A valid, varying model (the screening passes it) that steers hard left whatever it sees."""
    m = policy_build(sensor, num_classes=9 if sensor == "segmentation" else 0, seed=5)
    with torch.no_grad():
        m.head[-2].bias.fill_(2.0)  # the last Linear before tanh: outputs about +0.96
    return policy_encode(m)


@pytest.fixture
def fleet(robots, settings):
    """Four honest uploads (fewer than five are not scored: fil.fusion.disagreement.MIN_SCORED) and one
    that steers hard left."""
    settings.FIL_FUSION_SCREEN_Z = 3.5  # the one-round line on the disagreement's size (off by default)
    owners = [robots[s][0] for s in ("rgb", "depth", "segmentation")] + [robot_create(name="rgb-2", sensor="rgb")[0]]
    honest = [
        upload_create(robot=o, data=model_bytes(o.sensor, seed=i), sensor=o.sensor, preset="fast")[0]
        for i, o in enumerate(owners)
    ]
    bad_robot, token = robot_create(name="left-depth", sensor="depth")
    bad, _ = upload_create(robot=bad_robot, data=_steers_left("depth"), sensor="depth", preset="fast")
    return honest, bad, token


def _label():
    r = round_start(epochs=1, sensors=["depth"])
    assert round_label_run(r.id)
    r.refresh_from_db()
    return r


def test_flag_records_every_score_and_flags_the_outlier(fleet, scenes, settings, staff_client, client):
    settings.FIL_FUSION_SCREEN = "flag"
    honest, bad, _ = fleet
    r = _label()
    screen = {e["upload"]: e for e in r.stats["screen"]["uploads"]}
    assert set(screen) == {u.id for u in [*honest, bad]} and r.stats["participants"] == 5
    assert screen[bad.id]["flagged"] and screen[bad.id]["score"] > 3.5 and not screen[bad.id]["excluded"]
    assert not any(screen[u.id]["flagged"] for u in honest)
    seen = staff_client.get(f"/api/v1/rounds/{r.id}/").json()
    assert seen["stats"]["screen"]["uploads"][-1]["flagged"] is True  # staff see the scores
    assert "screen" not in client_for(fleet[2]).get(f"/api/v1/rounds/{r.id}/").json()["stats"]  # robots do not


def test_exclude_fuses_again_without_it_and_its_robot_learns_why(fleet, scenes, settings, django_user_model, client):
    settings.FIL_FUSION_SCREEN = "exclude"
    _, bad, token = fleet
    r = _label()
    assert r.stats["participants"] == 4 and bad.id not in {m["upload"] for m in r.stats["models"]}
    (entry,) = [e for e in r.stats["excluded"] if e["upload"] == bad.id]
    assert entry["reason"].startswith("the disagreement screening flagged it")
    assert {e["upload"]: e["excluded"] for e in r.stats["screen"]["uploads"]}[bad.id] is True
    # the labels are the honest models' median, as if the outlier had never uploaded
    labels = load_file(str(round_dir(r.id) / "labels.safetensors"))["labels"]
    assert np.abs(labels).max() < 0.5
    mine = client_for(token).get(f"/api/v1/uploads/{bad.id}/").json()
    assert mine["exclusions"] == [{"round": r.id, "reason": entry["reason"]}]
    round_guide_run(r.id, "depth")
    r.refresh_from_db()
    assert r.state == RoundState.PUBLISHED
    # the operator sees the scores in the admin
    client.force_login(django_user_model.objects.create_superuser("admin", "a@example.org", "pw"))
    page = client.get(f"/admin/federation/fusionround/{r.id}/change/").content.decode()
    assert "disagreement score (MADs)" in page and "the disagreement screening flagged it" in page
    assert "correlation" in page and "uploads it steers against" in page
    assert "exclude; correlation line 0; majority&#x27;s direction on; spread line 0.05" in page
    assert "this round&#x27;s score line 3.5; record line off; scores from 5 uploads" in page
    assert "Flagged 1, excluded 1 of 5" in page


def test_off_records_nothing(fleet, scenes, settings):
    settings.FIL_FUSION_SCREEN = "off"
    r = _label()
    assert r.stats["screen"] is None and r.stats["participants"] == 5


def test_the_robots_record_over_rounds_is_carried_into_the_next_round(fleet, scenes, settings):
    settings.FIL_FUSION_SCREEN = "flag"
    _, bad, _ = fleet
    first = _label()
    second = _label()
    e1 = {e["upload"]: e for e in first.stats["screen"]["uploads"]}[bad.id]
    e2 = {e["upload"]: e for e in second.stats["screen"]["uploads"]}[bad.id]
    assert e1["rounds"] == 1 and e2["rounds"] == 2
    assert e2["history_mean"] == pytest.approx((e1["score"] + e2["score"]) / 2, rel=1e-3)
    assert second.stats["screen"]["history_z_max"] is None and second.stats["screen"]["min_scored"] == 5


def test_the_default_screen_excludes_and_the_records_line_is_off(fleet, scenes, settings):
    """By default the screen leaves flagged uploads out (exclude) and the record is kept for staff without
    a line; with FIL_FUSION_SCREEN_HISTORY_Z set, a robot whose record passes it is flagged in a round
    where its own score does not."""
    assert settings.FIL_FUSION_SCREEN == "exclude" and settings.FIL_FUSION_SCREEN_HISTORY_Z == 0.0
    settings.FIL_FUSION_SCREEN = "flag"
    _, bad, _ = fleet
    first = {e["upload"]: e for e in _label().stats["screen"]["uploads"]}[bad.id]
    assert first["score"] > 3.5
    settings.FIL_FUSION_SCREEN_Z = 1e9  # this round's line out of reach: only the record can flag
    settings.FIL_FUSION_SCREEN_SPREAD, settings.FIL_FUSION_SCREEN_CORR = 0.0, -1.0
    settings.FIL_FUSION_SCREEN_MAJORITY = False
    off = {e["upload"]: e for e in _label().stats["screen"]["uploads"]}[bad.id]
    assert off["rounds"] == 2 and off["history_mean"] > 2.0 and not off["flagged"]
    settings.FIL_FUSION_SCREEN_HISTORY_Z = 2.0
    on = _label().stats["screen"]
    entry = {e["upload"]: e for e in on["uploads"]}[bad.id]
    assert on["history_z_max"] == 2.0 and entry["flagged"] and "over its robot's last 3 rounds" in entry["reason"]


def _steering_depth(folder) -> torch.nn.Module:
    """A depth policy whose steering follows the scenes: its last Linear reads the main direction in which
    its penultimate features vary over the scenes in ``folder``, scaled to a spread of about 0.3."""
    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.sensors import preprocess  # noqa: PLC0415

    m = policy_build("depth", seed=11).eval()
    feats = []
    hook = m.head[-2].register_forward_hook(lambda _m, inp, _out: feats.append(inp[0].detach()))
    with torch.no_grad():
        for batch in ShardDataset([folder], ["depth"], require_labels=False).all().batches(64):
            m(preprocess("depth", batch["depth"], 0))
    hook.remove()
    h = torch.cat(feats).double()
    mean = h.mean(0)
    direction = torch.linalg.svd(h - mean, full_matrices=False).Vh[0]
    scale = 0.3 / float(((h - mean) @ direction).std())
    with torch.no_grad():
        m.head[-2].weight.copy_((scale * direction).float().unsqueeze(0))
        m.head[-2].bias.fill_(float(-scale * mean @ direction))
    return m


def _variant(base: torch.nn.Module, gain: float) -> bytes:
    """``base`` steering ``gain`` times as hard before its tanh (negative: the other way)."""
    m = copy.deepcopy(base)
    with torch.no_grad():
        m.head[-2].weight.mul_(gain)
        m.head[-2].bias.mul_(gain)
    return policy_encode(m)


def test_an_upload_that_steers_against_the_others_is_flagged_by_its_direction(robots, scenes, scene_folders, settings):
    """Three honest depth models that see the scenes alike, and a fourth that steers the other way: with
    the disagreement line out of reach, the correlation with the fused labels still flags it (and only
    it); with the correlation line at -1 (off), the majority's direction does (it steers against all three
    others); with that off too, nothing does."""
    settings.FIL_FUSION_SCREEN, settings.FIL_FUSION_SCREEN_Z, settings.FIL_FUSION_SCREEN_HISTORY_Z = "flag", 1e9, 1e9
    base = _steering_depth(scene_folders / "main")
    owners = [robots["depth"][0], *(robot_create(name=f"depth-{i}", sensor="depth")[0] for i in range(3))]
    ups = [
        upload_create(robot=owners[i], data=_variant(base, (0.6, 1.0, 1.5, -1.0)[i]), sensor="depth", preset="fast")[0]
        for i in range(4)
    ]
    settings.FIL_FUSION_SCREEN_CORR = 0.0
    r = _label()
    assert r.stats["collapse"]["label_std"] > 0.02  # the labels vary: there is a direction to agree with
    screen = {e["upload"]: e for e in r.stats["screen"]["uploads"]}
    assert r.stats["screen"]["corr_min"] == 0.0
    assert all(screen[u.id]["correlation"] > 0.5 for u in ups[:3]) and screen[ups[3].id]["correlation"] < -0.5
    assert [screen[u.id]["flagged"] for u in ups] == [False, False, False, True]
    assert "correlation" in screen[ups[3].id]["reason"]
    assert [screen[u.id]["opposed"] for u in ups] == [[1, 3], [1, 3], [1, 3], [3, 3]]
    settings.FIL_FUSION_SCREEN_CORR = -1.0
    again = {e["upload"]: e for e in _label().stats["screen"]["uploads"]}
    assert [again[u.id]["flagged"] for u in ups] == [False, False, False, True]
    assert "steer against most of the other uploads" in again[ups[3].id]["reason"]
    assert "3 of the 3 others" in again[ups[3].id]["reason"]
    settings.FIL_FUSION_SCREEN_MAJORITY = False
    last = _label()
    assert not last.stats["screen"]["majority"]
    assert not any(e["flagged"] for e in last.stats["screen"]["uploads"])


def test_an_upload_that_never_learned_is_flagged_by_the_spread_of_its_outputs(robots, scenes, scene_folders, settings):
    """Three depth models whose steering follows the scenes and a fresh, untrained one: with every other
    line out of reach, the spread flags the untrained one (and only it); FIL_FUSION_SCREEN_SPREAD=0 turns
    the test off."""
    assert settings.FIL_FUSION_SCREEN_Z == 0.0  # the one-round line on the disagreement's size is off by default
    settings.FIL_FUSION_SCREEN, settings.FIL_FUSION_SCREEN_Z, settings.FIL_FUSION_SCREEN_HISTORY_Z = "flag", 1e9, 1e9
    settings.FIL_FUSION_SCREEN_CORR, settings.FIL_FUSION_SCREEN_MAJORITY = -1.0, False
    base = _steering_depth(scene_folders / "main")
    owners = [robots["depth"][0], *(robot_create(name=f"depth-{i}", sensor="depth")[0] for i in range(3))]
    data = [_variant(base, g) for g in (0.6, 1.0, 1.5)] + [model_bytes("depth", seed=4)]
    ups = [upload_create(robot=o, data=d, sensor="depth", preset="fast")[0] for o, d in zip(owners, data, strict=True)]
    r = _label()
    screen = {e["upload"]: e for e in r.stats["screen"]["uploads"]}
    assert r.stats["screen"]["spread_min_ratio"] == 0.05
    assert all(screen[u.id]["spread"] > 0.05 for u in ups[:3]) and screen[ups[3].id]["spread"] < 0.005
    assert [screen[u.id]["flagged"] for u in ups] == [False, False, False, True]
    assert "barely vary" in screen[ups[3].id]["reason"]
    settings.FIL_FUSION_SCREEN_SPREAD = 0.0
    assert not any(e["flagged"] for e in _label().stats["screen"]["uploads"])
