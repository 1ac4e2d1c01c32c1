"""A worker lost mid-round is found lost and its step sent again at once, not at the ten-minute deadline (issue 37).

The real stack with the shipped defaults (PostgreSQL and Redis; FIL_WORKER_STALE_S 30, FIL_ROUND_STALE_S
600, the round sweep each minute): the worker's whole process group is SIGKILLed while it labels, and
again while it trains the guides; a fresh worker starts under the same name. Its first heartbeat carries
a new start token, so the steps its predecessor held are known lost and sent again at once
(cloud_server.federation.rounds.round_resume_lost), one guide per sensor, no stray file. Without it the
message would wait unacknowledged in Redis (visibility timeout 3 h) and the sweep's 600 s deadline.

What the test asserts is the mechanism, not the clock: the step was sent again by the lost-worker path (its
log line names the step and the lost holder), and the round published well before the 600 s deadline could
have fired. The time from the fresh worker's readiness to publication is printed; the issue's 60 s target is
a measured figure (docs/benchmarks.md, 33-39 s on an idle machine), not a timed assertion, since these
machines are shared and noisy.
"""

from __future__ import annotations

import os
import time
import uuid

import pytest

from .conftest import HAVE_PRODUCTION, SETTINGS, _drop_postgres, _fresh_postgres, redis_broker, stack_on
from .test_faults import _wait
from .test_round_end_to_end import PRIVATE, _upload, trained_models  # noqa: F401 (the fixture)

# the shipped defaults for every deadline a lost worker meets: only the test's training length is its own
DEFAULTS = {
    k: v for k, v in SETTINGS.items() if k not in ("FIL_WORKER_STALE_S", "FIL_ROUND_STALE_S", "FIL_ROUND_SWEEP_S")
}
ROBOTS_PER_SENSOR = 3  # enough models that labelling lasts long enough to be killed in
ROUND_STALE_DEFAULT_S = 600  # the sweep's deadline, the last resort this mechanism must beat

pytestmark = pytest.mark.skipif(
    not HAVE_PRODUCTION and os.environ.get("CI") != "true", reason="needs PostgreSQL and Redis (make test)"
)


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    if not HAVE_PRODUCTION:
        pytest.fail("CI must test PostgreSQL and Redis: FIL_TEST_POSTGRES_URL and FIL_TEST_REDIS_URL are not set")
    database, db_url = _fresh_postgres()
    try:
        folder = tmp_path_factory.mktemp("lost")
        with stack_on(folder, "production", db_url, redis_broker(), settings=DEFAULTS, frames=1200) as c:
            yield c
    finally:
        _drop_postgres(database)


def _fleet(cloud, trained_models) -> None:  # noqa: F811
    for sensor, data in trained_models.items():
        for i in range(ROBOTS_PER_SENSOR):
            token = cloud.create_robot(f"lost-{sensor}-{i}", sensor)
            up = _upload(cloud, token, sensor, data, str(uuid.uuid4()))
            assert up.status_code == 201, f"{up.text}\n{cloud.logs()}"


def _wait_for_state(cloud, rid: int, state: str, timeout: float) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        r = cloud.staff_client().round_get(rid)
        if r["state"] == state:
            return r
        assert r["state"] not in ("published", "failed", "degraded"), f"round {rid} passed {state}: {r['state']}"
        time.sleep(0.1)
    raise AssertionError(f"round {rid} never reached {state}\n{cloud.logs()}")


def _kill_and_recover(cloud, rid: int) -> tuple[float, dict, str]:
    """SIGKILL the worker, start a fresh one; return the seconds from its readiness to the round's end, the
    round, and what the fresh worker logged meanwhile."""
    log = cloud.data_dir / "worker.log"
    offset = log.stat().st_size if log.exists() else 0
    cloud.kill_worker()  # SIGKILL to the process group: the task in flight is never acknowledged
    ready = cloud.start_worker(wait_ready=120)
    after = _wait(cloud, rid, ("published", "failed"), ROUND_STALE_DEFAULT_S)
    took = time.time() - ready
    with open(log, "rb") as f:
        f.seek(offset)
        return took, after, f.read().decode(errors="replace")


def _files(cloud) -> list[str]:
    folder = cloud.data_dir / "media" / "guides"
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_a_round_whose_worker_is_lost_mid_labelling_or_mid_training_is_sent_again_and_published(
    cloud,
    trained_models,  # noqa: F811
):
    _fleet(cloud, trained_models)
    staff = cloud.staff_client()
    took, rounds = {}, []
    # killed as soon as the round is seen in the step; the guides' epochs are few enough that what the
    # round still has to do after the fresh worker takes it fits the minute on this machine
    for step, state in (("labelling", "labelling"), ("training", "training")):
        rid = staff.round_start(epochs=4)["id"]
        rounds.append(rid)
        _wait_for_state(cloud, rid, state, 300)
        took[step], after, logged = _kill_and_recover(cloud, rid)
        assert after["state"] == "published", f"{after.get('error')}\n{cloud.logs()}"
        assert sorted(g["sensor"] for g in after["guides"]) == sorted(after["sensors"])  # one guide per sensor
        # the 2,400 scenes are labelled in chunks (FIL_LABEL_CHUNK_SCENES 1024): a chunk or the merge lost is
        # sent again within the same attempt, the plan step lost starts one more; training never relabels
        assert after["attempts"] in ((1, 2) if step == "labelling" else (1,)), after
        assert after["progress"].get("chunks") == 3, after["progress"]
        # the lost-worker path sent it again (the sweep's deadline never fired), naming the step it found lost
        lost_step = "label" if step == "labelling" else "guide:"
        resent = [ln for ln in logged.splitlines() if f"round {rid}: {lost_step}" in ln and "which is lost" in ln]
        assert resent, f"{step}: no step of round {rid} was sent again as lost\n{logged[-3000:]}"
        print(f"[{step}] killed; published {took[step]:.1f} s after the fresh worker was ready")
        assert took[step] < ROUND_STALE_DEFAULT_S / 2, f"{step}: {took[step]:.1f} s\n{cloud.logs()}"
    # every guide file belongs to exactly one published guide: nothing doubled, nothing stray
    guides = [g for rid in rounds for g in staff.round_get(rid)["guides"]]
    assert len(_files(cloud)) == len(guides) == 2 * len(PRIVATE), (_files(cloud), guides)
