"""LocalCloud.check_alive: a waiter learns at once that a process of the cloud has exited."""

from __future__ import annotations

import subprocess
import sys

import pytest

from onebox.cloud import LocalCloud


def test_check_alive_names_the_process_that_exited_and_its_status(tmp_path):
    cloud = LocalCloud(tmp_path)
    (tmp_path / "worker.log").write_text("CRITICAL Unrecoverable error: JSONDecodeError\n")
    cloud.procs["web"] = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        cloud.procs["worker"] = subprocess.Popen([sys.executable, "-c", "raise SystemExit(1)"])
        cloud.procs["worker"].wait()
        with pytest.raises(RuntimeError, match=r"the worker process died \(exit 1\)(?s:.*)Unrecoverable error"):
            cloud.check_alive()
        del cloud.procs["worker"]
        cloud.check_alive()  # the web server still runs: nothing to say
    finally:
        cloud.procs["web"].kill()
        cloud.procs["web"].wait()
