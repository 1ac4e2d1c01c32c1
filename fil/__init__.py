"""Django-free learning core shared by the cloud and the robots.

Imports torch, numpy and safetensors only; never django, celery, pybullet, requests or the world.

* :mod:`fil.sensors`: the sensor registry and the preprocessing of raw frames;
* :mod:`fil.presets`, :mod:`fil.policy`: VGG-style policy networks (``features`` + ``head``) by preset;
* :mod:`fil.dataset`, :mod:`fil.sources`: demonstration and scene folders, batches for training;
* :mod:`fil.npfile`: numpy arrays to safetensors files, packed first (the numpy writer saves views wrong);
* :mod:`fil.train`: behavioural cloning with L2 regularisation (formulas 1-2 and 5);
* :mod:`fil.fusion`: fusion rules and labelling the cloud's scenes (formulas 3-4);
* :mod:`fil.guide`, :mod:`fil.transfer`: guide training and layer transfer;
* :mod:`fil.wire`, :mod:`fil.runtime`: the wire format, its one strict decoder, model files, a driver.
"""
