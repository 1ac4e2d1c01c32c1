"""The sensors and the weathers are written once (fil.names): every list of them is that tuple itself."""

from __future__ import annotations

from experiments import config
from fil import envvars, names, sensors
from onebox import demo, demo_report
from sim import scenes, weather
from sim import sensors as sim_sensors


def test_the_sensors_and_weathers_are_written_once():
    assert sim_sensors.SENSORS is names.SENSORS and sensors.SENSOR_NAMES is names.SENSORS
    assert config.SENSORS is names.SENSORS
    assert weather.WEATHERS is names.WEATHERS and config.WEATHERS is names.WEATHERS
    assert demo.WEATHERS is names.WEATHERS and demo_report.WEATHERS is names.WEATHERS
    assert scenes.BAD_WEATHERS == names.BAD_WEATHERS
    assert envvars.VARS["FIL_SENSOR"].choices == names.SENSORS
    assert envvars.VARS["FIL_GUIDE_SENSORS"].default == list(names.SENSORS)
