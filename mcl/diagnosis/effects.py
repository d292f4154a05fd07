"""The library of candidate effects: names and parameters as in :mod:`mcl.simulate`, the
physics each stands for, and when a fitted value is large enough to matter.

Geometric effects (``range_bias``, ``latency``, ``mount_offset``, ``motion_distortion``) are
parameters of :class:`mcl.diagnosis.residuals.SimState` and are fitted jointly by
Gauss-Newton on the ranges; ``noise`` is the hit-component spread; ``raydrop`` a logistic
model of the no-return indicator in the incidence angle. ``mirror`` and ``glass`` (segments
the map lacks) are fitted by :mod:`.specular`, ``mixed_pixels`` and ``unmapped_objects`` by
:mod:`.clutter`.
"""

from __future__ import annotations

import math

GEOMETRIC = ("range_bias", "latency", "mount_offset", "motion_distortion")
FITTED = GEOMETRIC + ("noise", "raydrop")
NOT_FITTED = ()
SPECULAR = ("mirror", "glass")  # fitted by mcl.diagnosis.specular
MOTION = ("latency", "motion_distortion")  # need motion (odometry / a moving reference)
CLUTTER = ("mixed_pixels", "unmapped_objects")  # fitted by mcl.diagnosis.clutter

#: parameter slots of each geometric effect in the Gauss-Newton vector
SLOTS = {"range_bias": ("scale", "offset_m"), "latency": ("delay_s",),
         "mount_offset": ("x_m", "y_m", "yaw_rad"), "motion_distortion": ("scan_time_s",)}

#: smallest effect that matters (practical significance, on top of the held-out gain)
PRACTICAL = {"range_bias": {"scale": 0.002, "offset_m": 0.005}, "latency": {"delay_s": 0.003},
             "mount_offset": {"x_m": 0.01, "y_m": 0.01, "yaw_rad": 0.002},
             "motion_distortion": {"scan_time_s": 0.02}, "noise": {"ratio": 0.3},
             "raydrop": {}}


def practically_significant(name: str, params: dict, nominal_sigma: float) -> bool:
    if name in ("mirror", "glass"):  # a segment long enough to matter (mcl.diagnosis.specular)
        return params["length_m"] >= 0.2
    if name in CLUTTER:  # mcl.diagnosis.clutter
        from .clutter import practically_significant as clutter_significant

        return clutter_significant(name, params)
    if name == "range_bias":
        return (abs(params["scale"] - 1.0) > PRACTICAL[name]["scale"]
                or abs(params["offset_m"]) > PRACTICAL[name]["offset_m"])
    if name == "noise":
        return abs(params["sigma_m"] / nominal_sigma - 1.0) > PRACTICAL[name]["ratio"]
    if name == "raydrop":
        return params["incidence_deg"] < 88.0
    return any(abs(params[k]) > v for k, v in PRACTICAL[name].items())


def explanation(name: str, p: dict) -> str:
    """One sentence naming the physics of a fitted effect."""
    if name in ("mirror", "glass"):
        from .specular import explanation as specular_explanation

        return specular_explanation(name, p)
    if name in CLUTTER:
        from .clutter import explanation as clutter_explanation

        return clutter_explanation(name, p)
    if name == "range_bias":
        return (f"The ranges are scaled by {p['scale']:.4f} and offset by "
                f"{1000 * p['offset_m']:+.1f} mm everywhere, independent of motion: a range "
                f"calibration error of the scanner (time-of-flight zero point and clock).")
    if name == "latency":
        return (f"Each scan was measured {1000 * p['delay_s']:.1f} ms before its stamp, so the"
                f" whole scan is shifted by the robot's motion over that delay (rotated in "
                f"turns): a timestamp latency between the scanner and the robot clock.")
    if name == "mount_offset":
        return (f"The laser sits {100 * p['x_m']:+.1f} cm / {100 * p['y_m']:+.1f} cm and "
                f"{math.degrees(p['yaw_rad']):+.2f} deg off its declared mount: an extrinsic "
                f"calibration error that rotates every scan and swings it on a lever arm.")
    if name == "motion_distortion":
        return (f"Beams are measured over a {1000 * p['scan_time_s']:.0f} ms sweep (stamp at "
                f"the {p['stamp_beam']} beam) while the robot moves: rolling-shutter motion "
                f"distortion of a rotating scanner.")
    if name == "noise":
        return (f"The range noise is {1000 * p['sigma_m']:.1f} mm, not the nominal "
                f"{1000 * p['nominal_sigma_m']:.1f} mm: the scanner is noisier (or the "
                f"surfaces rougher) than simulated.")
    if name == "raydrop":
        return (f"Beams hitting surfaces beyond about {p['incidence_deg']:.0f} deg incidence "
                f"return nothing (width {p['width_deg']:.1f} deg): too little light is "
                f"scattered back at grazing incidence.")
    return name


def profile_section(name: str, p: dict, unc: dict) -> dict:
    """The ``effects:`` section of one finding, as ``mcl simulate --effects`` reads it
    (uncertainties as ``*_std`` keys, which the simulator ignores)."""
    if name in ("mirror", "glass"):
        from .specular import profile_section as specular_section

        return specular_section(name, p, unc)
    if name in CLUTTER:
        from .clutter import profile_section as clutter_section

        return clutter_section(name, p, unc)
    keys = {"range_bias": ("scale", "offset_m"), "latency": ("delay_s",),
            "mount_offset": ("x_m", "y_m", "yaw_rad"),
            "motion_distortion": ("scan_time_s", "stamp_beam"), "noise": ("sigma_m",),
            "raydrop": ("incidence_deg", "width_deg", "segments")}[name]
    out = {k: p[k] for k in keys}
    for k, v in unc.items():
        out[f"{k}_std"] = v
    return out
