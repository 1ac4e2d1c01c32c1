"""The simulated driving world: PyBullet tracks, a car, three sensors from one render, weather,
the expert driver, a Gymnasium env and closed-loop evaluation.

Never imports cloud_server, django or fil.
"""
