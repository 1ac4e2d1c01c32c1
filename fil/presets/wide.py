"""``wide``: ``fast``'s layout with twice its channels (a mid-size preset, 2026-12-17).

Made to ask whether rgb's trouble with obstacles is the net's width: the same five 3×3 convolutions,
stride-2 stem and FC head as ``fast``, with 32-64-128-128-128 channels. About 458k parameters for rgb,
roughly a third of ``fast``'s training rate here (``fil bench`` prints both).
"""

from fil.presets.base import PolicyPreset

WIDE = PolicyPreset(
    name="wide",
    blocks=((32,), (64,), (128,), (128, 128)),
    head=(128, 32),
    first_stride=2,
    dropout=0.1,
    description="fast's layout with twice the channels (32-64-128-128-128), FC 128-32; a mid-size preset",
)
