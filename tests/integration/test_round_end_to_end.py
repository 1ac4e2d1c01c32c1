"""Real robots' models over real HTTP, a real round in a real Celery worker on real sim scenes, and the
published guides downloaded, checked and loaded."""

from __future__ import annotations

import hashlib
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import requests
import torch

from fil.dataset import ShardDataset
from fil.policy import policy_build
from fil.sources import DatasetSource
from fil.train import TrainConfig, train_bc
from fil.wire import policy_decode, policy_encode

PRIVATE = {"rgb": "town", "depth": "rural", "segmentation": "highway"}


@pytest.fixture(scope="module")
def trained_models(tmp_path_factory):
    """One small policy per sensor, trained on demonstrations from its robot's own family."""
    from sim.collect import CollectConfig, collect  # noqa: PLC0415

    torch.set_num_threads(2)
    out = {}
    for sensor, family in PRIVATE.items():
        folder = tmp_path_factory.mktemp(f"robot-{sensor}")
        collect(CollectConfig(family, 1, 300, sensors=(sensor,), episode_frames=60), folder, progress=False)
        train, val = ShardDataset(folder, [sensor]).split(0.2)
        model = policy_build(sensor, num_classes=9)
        train_bc(model, DatasetSource(train, sensor), DatasetSource(val, sensor), TrainConfig(epochs=2), progress=False)
        out[sensor] = policy_encode(model)
    return out


def _upload(stack, token: str, sensor: str, data: bytes, key: str) -> requests.Response:
    return requests.post(
        f"{stack.url}/api/v1/uploads/",
        headers={"Authorization": f"Bearer {token}", "Idempotency-Key": key},
        files={"file": ("model.safetensors", data, "application/octet-stream")},
        data={"sensor": sensor, "preset": "fast", "metrics": '{"val_mae": 0.1}'},
        timeout=60,
    )


def test_a_full_round_through_the_worker(stack, trained_models):
    tokens = {s: stack.create_robot(f"{s}-{stack.backend}", s) for s in PRIVATE}
    for sensor, data in trained_models.items():
        key = str(uuid.uuid4())
        first = _upload(stack, tokens[sensor], sensor, data, key)
        assert first.status_code == 201, first.text
        replay = _upload(stack, tokens[sensor], sensor, data, key)  # a retry after a lost response
        assert replay.status_code == 201 and replay.json()["id"] == first.json()["id"]
    bad = _upload(stack, tokens["rgb"], "rgb", b"\x80\x04garbage", str(uuid.uuid4()))
    assert bad.status_code == 400 and bad.json()["error"]["code"] == "pickle"

    staff = stack.staff_client()
    rid = staff.round_start(epochs=2)["id"]
    r = staff.round_wait(rid, timeout=600)
    assert r["state"] == "published", f"{r.get('error')}\n{stack.logs()}"
    assert len(r["participants"]) == 3 and r["stats"]["scenes"] == 300 and "audit" in r["stats"]
    assert r["stats"]["timings"]["labelling_s"] > 0

    for sensor, token in tokens.items():
        h = {"Authorization": f"Bearer {token}"}
        meta = requests.get(f"{stack.url}/api/v1/guides/{sensor}/", headers=h, timeout=30).json()
        assert meta["round"] == rid
        w = requests.get(f"{stack.url}/api/v1/guides/{sensor}/weights/", headers=h, timeout=60)
        assert w.status_code == 200 and hashlib.sha256(w.content).hexdigest() == meta["sha256"]
        assert w.headers["ETag"] == f'"{meta["sha256"]}"'
        model = policy_decode(w.content, expected_sensor=sensor).to_model()
        assert model.sensor == sensor
        same = requests.get(
            f"{stack.url}/api/v1/guides/{sensor}/weights/",
            timeout=30,
            headers={**h, "If-None-Match": w.headers["ETag"]},
        )
        assert same.status_code == 304

    health = staff.health()
    vendor = "postgresql" if stack.backend == "production" else "sqlite"
    assert health["ok"] and health["database"]["vendor"] == vendor  # staff see the details
    anonymous = requests.get(f"{stack.url}/api/v1/health/", timeout=10).json()
    assert anonymous == {"database": {"ok": True}, "broker": {"ok": True}, "worker": {"ok": True}, "ok": True}


def _broken(sensor: str, kind: str) -> bytes:
    """Valid files of broken models: ``constant`` steers +0.46 whatever it sees; ``huge`` has finite weights
    (the decoder accepts them) whose outputs overflow to NaN."""
    m = policy_build(sensor, num_classes=9, seed=11)
    with torch.no_grad():
        if kind == "constant":
            m.head[-2].weight.zero_()
            m.head[-2].bias.fill_(0.5)
        else:
            for p in m.parameters():
                p.mul_(1e30)
    return policy_encode(m)


def _finished(stack, body: dict) -> dict:
    staff = stack.staff_client()
    return staff.round_wait(staff.round_start(**body)["id"], timeout=600)


def test_a_constant_and_a_huge_model_are_left_out_and_the_round_publishes_the_clean_labels(stack, trained_models):
    ids = {}
    for sensor, data in trained_models.items():
        token = stack.create_robot(f"honest-{sensor}-{stack.backend}", sensor)
        ids[sensor] = _upload(stack, token, sensor, data, str(uuid.uuid4())).json()["id"]
    for kind, sensor in (("constant", "depth"), ("huge", "rgb")):
        token = stack.create_robot(f"{kind}-{sensor}-{stack.backend}", sensor)
        resp = _upload(stack, token, sensor, _broken(sensor, kind), str(uuid.uuid4()))
        assert resp.status_code == 201, resp.text  # valid files: stored, for the round to contain
        ids[kind] = resp.json()["id"]
    clean = _finished(stack, {"epochs": 1, "uploads": [ids[s] for s in PRIVATE]})
    mixed = _finished(stack, {"epochs": 1, "uploads": sorted(ids.values())})
    assert clean["state"] == "published" and mixed["state"] == "published", mixed.get("error")
    left_out = {e["upload"]: e["reason"] for e in mixed["stats"]["excluded"]}
    assert set(left_out) == {ids["constant"], ids["huge"]}
    assert "whatever it sees" in left_out[ids["constant"]] and "NaN or infinite" in left_out[ids["huge"]]
    assert mixed["participant_count"] == 3 and {g["sensor"] for g in mixed["guides"]} == set(PRIVATE)
    assert mixed["stats"]["screen"]["mode"] == "exclude"  # the server's default screen, left out nothing honest
    # the fused labels are the clean round's: the broken models moved nothing
    a, b = clean["stats"], mixed["stats"]
    assert b["label"]["mean"] == pytest.approx(a["label"]["mean"], abs=1e-6)
    assert b["label"]["std"] == pytest.approx(a["label"]["std"], abs=1e-6)
    assert b["audit"]["sample"]["fused"] == pytest.approx(a["audit"]["sample"]["fused"], abs=1e-4)


def test_concurrent_retries_with_one_key_store_one_upload(stack, trained_models):
    token = stack.create_robot(f"racer-{stack.backend}", "depth")
    key = str(uuid.uuid4())
    with ThreadPoolExecutor(10) as pool:
        resps = list(pool.map(lambda _: _upload(stack, token, "depth", trained_models["depth"], key), range(10)))
    assert [r.status_code for r in resps] == [201] * 10, [r.text for r in resps if r.status_code != 201]
    assert len({r.json()["id"] for r in resps}) == 1
    mine = requests.get(f"{stack.url}/api/v1/uploads/", headers={"Authorization": f"Bearer {token}"}, timeout=30)
    assert mine.json()["count"] == 1


CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def test_the_admin_shows_a_finished_round_in_a_real_browser(stack, tmp_path):
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium package (.ci/run does)")
    from playwright.sync_api import sync_playwright  # noqa: PLC0415

    rounds = requests.get(f"{stack.url}/api/v1/rounds/", auth=stack.staff, timeout=30).json()["results"]
    done = [r for r in rounds if r["state"] == "published"]
    assert done, "no published round: the round test above must run first"
    rid = done[0]["id"]
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(f"{stack.url}/admin/login/")
        page.fill("#id_username", stack.staff[0])
        page.fill("#id_password", stack.staff[1])
        page.click("input[type=submit]")
        page.wait_for_selector("#user-tools")
        page.goto(f"{stack.url}/admin/federation/fusionround/")
        assert page.locator("text=published").count() >= 1
        page.click(f"a[href$='/fusionround/{rid}/change/']")
        page.wait_for_selector("table.fil-participants")
        text = page.inner_text("#content")
        for sensor in PRIVATE:
            assert f"{sensor}-{stack.backend}" in text  # every participant's robot
        assert "against the audit subset" in text and "scenes" in text
        plots = page.locator("img.fil-plot")
        assert plots.count() == 4
        for i in range(plots.count()):  # every plot decoded and laid out by the browser
            assert plots.nth(i).evaluate("img => img.complete && img.naturalWidth > 100")
        page.screenshot(path=str(ARTIFACTS / f"admin-round-{stack.backend}.png"), full_page=True)
        browser.close()
    assert (ARTIFACTS / f"admin-round-{stack.backend}.png").stat().st_size > 10_000
