"""``fast``: the default preset, sized for training on two CPU cores.

VGG-style: 3×3 convolutions with ReLU in blocks that end in 2×2 max pooling, the last block doubled; the
first conv has stride 2 so that a 64×64 frame costs a quarter of the work. About 135k parameters for rgb.
Measured on this project's 2-core machines: about 4,000 training samples/s at 64×64, batch 64.
"""

from fil.presets.base import PolicyPreset

FAST = PolicyPreset(
    name="fast",
    blocks=((16,), (32,), (64,), (64, 64)),
    head=(128, 32),
    first_stride=2,
    dropout=0.1,
    description="VGG-style 5 convs, stride-2 stem, FC 128-32; default for 2-CPU machines",
)
