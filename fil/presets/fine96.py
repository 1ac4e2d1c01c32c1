"""``fine96``: ``fine`` on 96×96 frames (a research preset of the imitation study, 2026-12-17).

Made to ask whether rgb's trouble with obstacles is the camera's resolution rather than the net's: the
same layers as ``fine`` (stride-1 stem, 16-32-64-64-64 channels, FC 128-32) on frames of 96×96 pixels, so
an obstacle 40 m ahead covers 2.25 times the pixels and the head sees a 6×6 map instead of 4×4. Each
convolution does 2.25 times ``fine``'s work. It cut rgb's obstacles hit in the validation family from 57%
to 22% (reports/imitation-size), so the full experiment gives it to rgb. A robot of this preset collects
96×96 frames and drives with a camera of that size; a cloud takes it for a sensor whose frames it captures
at 96 (``FIL_FRAME_SIZES=rgb=96``) and refuses it, naming the sizes, elsewhere.
"""

from dataclasses import replace

from fil.presets.fine import FINE

FINE96 = replace(
    FINE,
    name="fine96",
    image_size=96,
    description="fine on 96x96 frames (6x6 map into the head); a research preset, not for the 64x64 cloud",
)
