"""scripts/compose_test.py's judgement, with a fake docker-compose (the real one runs in make compose-test):
a robot that restarts or fails, or a fleet that finishes without a published round, is a failure."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from .compose_file import ROOT

spec = importlib.util.spec_from_file_location("compose_test", ROOT / "scripts" / "compose_test.py")
ct = importlib.util.module_from_spec(spec)
sys.modules["compose_test"] = ct
spec.loader.exec_module(ct)


class FakeCompose:
    def __init__(self, states: dict[str, str]) -> None:
        self.states = states

    def state(self, service: str) -> str:
        return self.states.get(service, "running")


@pytest.fixture
def no_api(monkeypatch):
    monkeypatch.setattr(ct.time, "sleep", lambda s: None)

    def get(*a, **k):
        raise ct.requests.ConnectionError("no server in a unit test")

    monkeypatch.setattr(ct.requests, "get", get)


def _all(state: str) -> dict[str, str]:
    return dict.fromkeys(ct.ROBOTS, state)


def test_a_restarted_robot_fails_the_check(no_api):
    c = FakeCompose({**_all("running"), "robot-depth": "running, 1 restart(s)"})
    with pytest.raises(ct.Failed, match="robot-depth failed"):
        ct.wait_for_fleet(c, "http://x", ("u", "p"), timeout=60, t_up=ct.time.time())


def test_a_robot_that_exits_non_zero_fails_the_check(no_api):
    c = FakeCompose({**_all("exited 0"), "robot-segmentation": "exited 1"})
    with pytest.raises(ct.Failed, match="robot-segmentation failed: exited 1"):
        ct.wait_for_fleet(c, "http://x", ("u", "p"), timeout=60, t_up=ct.time.time())


def test_robots_done_without_a_published_round_fail_the_check(no_api):
    with pytest.raises(ct.Failed, match="no round was ever seen published"):
        ct.wait_for_fleet(FakeCompose(_all("exited 0")), "http://x", ("u", "p"), timeout=60, t_up=ct.time.time())


def test_a_fleet_that_never_finishes_times_out(no_api):
    with pytest.raises(ct.Failed, match="did not finish"):
        ct.wait_for_fleet(FakeCompose(_all("running")), "http://x", ("u", "p"), timeout=0, t_up=ct.time.time() - 1)


def test_the_first_published_round_is_timed(monkeypatch):
    monkeypatch.setattr(ct.time, "sleep", lambda s: None)

    class Resp:
        def json(self):
            return {"results": [{"state": "published"}]}

    monkeypatch.setattr(ct.requests, "get", lambda *a, **k: Resp())
    t_up = ct.time.time() - 42
    first = ct.wait_for_fleet(FakeCompose(_all("exited 0")), "http://x", ("u", "p"), timeout=600, t_up=t_up)
    assert 42 <= first < 60


def test_a_setting_is_key_equals_value_and_anything_else_is_refused():
    assert ct.setting("FIL_GUIDE_SENSOR_PRESETS=rgb=fine96") == ("FIL_GUIDE_SENSOR_PRESETS", "rgb=fine96")
    assert ct.setting("FIL_FRAME_SIZES=") == ("FIL_FRAME_SIZES", "")
    for bad in ("FIL_RGB_PRESET", "=fine96", "fil_rgb_preset=fine96", "FIL RGB=x"):
        with pytest.raises(ct.argparse.ArgumentTypeError, match="expected KEY=VALUE"):
            ct.setting(bad)


def test_the_guides_presets_to_check_come_from_the_settings():
    assert ct.guide_presets({"FIL_GUIDE_SENSOR_PRESETS": "rgb=fine96,depth=wide"}) == {"rgb": "fine96", "depth": "wide"}
    assert ct.guide_presets({}) == {}


def test_a_guide_of_another_preset_fails_the_check(monkeypatch):
    class Resp:
        status_code = 200
        text = "{}"
        content = b"x" * 2000

        def __init__(self, body):
            self.body = body

        def json(self):
            return self.body

    guides = [{"sensor": s, "preset": "fast"} for s in sorted(ct.SENSORS)]
    answers = {
        "/api/v1/health/": {"ok": True},
        "/api/v1/rounds/": {"results": [{"state": "published", "mode": "online", "degraded": False, "guides": guides}]},
    }
    monkeypatch.setattr(ct.requests, "get", lambda url, **k: Resp(answers[url.removeprefix("http://x")]))
    with pytest.raises(ct.Failed, match=r"the rgb guide has the preset the settings name, fine96 \(got \['fast'\]\)"):
        ct.check_fleet(FakeCompose({}), "http://x", "http://f", ("u", "p"), ("u", "p"), {"rgb": "fine96"})


def test_the_scripts_sensors_are_the_projects():
    from fil.names import SENSORS  # noqa: PLC0415

    assert set(SENSORS) == ct.SENSORS
