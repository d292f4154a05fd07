"""mirror_pre: detect, track and fold mirror reflections in 2D laser scans (Yang & Wang 2011).

The stage is implemented under its own issue; until then only the null stage exists in
``mcl.preprocess``.
"""
