"""``fil-bench soak``'s two-minute form (issue 37): the real stack (gunicorn, a Celery worker, PostgreSQL,
Redis) under robots that upload in a loop with online rounds; nothing may answer 5xx, every round must
finish and every accepted upload be stored exactly once. Memory growth is the long run's figure, not this."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from onebox.cloud import ROOT

pytestmark = pytest.mark.skipif(
    not os.environ.get("FIL_TEST_POSTGRES_URL") and os.environ.get("CI") != "true",
    reason="needs PostgreSQL and Redis (make test)",
)


def test_a_two_minute_soak_meets_its_correctness_targets(tmp_path):
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "onebox.system_bench",
            "soak",
            "--minutes",
            "2",
            "--robots",
            "3",
            "--every",
            "6",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    data = json.loads((tmp_path / "soak.json").read_text())
    assert data["five_xx"] == 0 and data["unfinished_rounds"] == []
    assert data["accepted_uploads"] > 0 and data["rows_at_end"]["uploads"] == data["accepted_uploads"]
    assert data["rounds"].get("published", 0) >= 1 and set(data["rounds"]) <= {"published"}
    assert len(data["samples"]) >= 10 and all(s["worker"]["processes"] >= 2 for s in data["samples"])
    assert (tmp_path / "soak.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| no 5xx answer | 0 | met |" in (tmp_path / "soak.md").read_text()
