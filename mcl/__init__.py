"""mcl: fast Monte Carlo localization for 2D lidars (numba), with mirror preprocessing."""

__version__ = "0.1.0"
