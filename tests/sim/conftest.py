from __future__ import annotations

import pytest

from sim.driving import Drive
from sim.generate import track_generate


@pytest.fixture(scope="module")
def town_drive():
    drive = Drive(track_generate("town", 1, 400.0))
    yield drive
    drive.close()
