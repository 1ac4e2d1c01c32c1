"""``paper``: closer to the paper's VGG-16-like policy network.

Thirteen 3×3 convolutions in five blocks (2, 2, 3, 3, 3) as in VGG-16, with narrower channels so that it
still trains on CPUs (a few hundred samples/s at best on 2 cores), and a three-layer FC head.
"""

from fil.presets.base import PolicyPreset

PAPER = PolicyPreset(
    name="paper",
    blocks=((32, 32), (64, 64), (128, 128, 128), (256, 256, 256), (256, 256, 256)),
    head=(512, 128),
    first_stride=1,
    dropout=0.3,
    description="VGG-16 layout (13 convs in 5 blocks), FC 512-128; for benchmarks and long experiments",
)
