"""``fine``: ``fast`` without its stride-2 stem (a mid-size preset, 2026-12-17).

Made to ask whether rgb's trouble with obstacles is resolution: ``fast``'s stem halves a 64×64 frame
before anything else sees it, and an obstacle 40 m ahead is a few pixels wide. The same channels and
head as ``fast`` with a stride-1 first convolution, so every block sees four times the pixels (a 4×4 map
into the head instead of 2×2). About 233k parameters for rgb, roughly a quarter of ``fast``'s training
rate here (``fil bench`` prints both).
"""

from fil.presets.base import PolicyPreset

FINE = PolicyPreset(
    name="fine",
    blocks=((16,), (32,), (64,), (64, 64)),
    head=(128, 32),
    first_stride=1,
    dropout=0.1,
    description="fast with a stride-1 stem (4x the pixels through every block), FC 128-32; a mid-size preset",
)
