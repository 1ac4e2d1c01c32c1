"""A robot: private demonstrations, local training, HTTP to the cloud (filled by the robot client issue).

Never imports cloud_server or django.
"""
