"""Django-free learning core shared by cloud and robots (filled by the fil core issue).

Imports torch, numpy and safetensors only; never django, celery, pybullet or requests.
"""
