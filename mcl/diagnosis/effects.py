"""The registry of candidate effects, as data: each effect name (as in :mod:`mcl.sim`) maps
to the family object that fits, explains, profiles and judges it. ``FAMILIES`` is also the
order of the greedy selection (:mod:`.selection`): the map's own surface error first (a
nuisance the rest is fitted on top of, :mod:`.map_error`), the geometric effects (they move
every beam), then mirror / glass segments, mixed pixels and unmapped objects on top of them,
then the noise spread and the ray drops of what is left."""

from __future__ import annotations

from .clutter import CLUTTER
from .geometric import GEOMETRIC
from .map_error import MAP_ERROR
from .noise import NOISE
from .raydrop import RAYDROP
from .specular import SPECULAR

FAMILIES = (MAP_ERROR, GEOMETRIC, SPECULAR, CLUTTER, NOISE, RAYDROP)
#: findings about the map, not effects the simulator replays (no profile section)
MAP_FINDINGS = MAP_ERROR.effects
FAMILY_OF = {name: family for family in FAMILIES for name in family.effects}
EFFECTS = tuple(FAMILY_OF)


def explanation(name: str, params: dict) -> str:
    """One sentence naming the physics of a fitted effect."""
    return FAMILY_OF[name].explain(name, params)


def profile_section(name: str, params: dict, uncertainty: dict) -> dict:
    """The ``effects:`` section of one finding, as ``mcl simulate --effects`` reads it
    (uncertainties as ``*_std`` keys, which the simulator ignores); None for a finding about
    the map (``MAP_FINDINGS``)."""
    return FAMILY_OF[name].profile(name, params, uncertainty)
