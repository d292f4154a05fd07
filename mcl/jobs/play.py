"""``mcl play``: publish a recording over DDS like ``ros2 bag play`` (see mcl.ros2.player)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..config import Config


def play(recording: str | Path, domain_id: int, config: Config | None = None,
         rate: float = 1.0, loop: bool = False, sync: bool = False, sync_timeout: float = 2.0,
         wait_subscriber: float = 10.0, laser_frame: str = "laser",
         stop: Callable[[], bool] = lambda: False, progress=None,
         log: Callable[[str, str], None] = lambda level, text: None) -> dict:
    """Play ``recording`` on ``domain_id``; returns the player's statistics."""
    from ..io import recording_kind
    from ..ros2.player import Player

    recording_kind(recording)  # fail early on a missing / unsupported recording
    config = config or Config()
    rc = config.recording
    player = Player(domain_id, odom_frame=rc.odom_frame_id, base_frame=rc.base_frame_id,
                    laser_frame=laser_frame)
    try:
        if wait_subscriber > 0 and not player.wait_for_subscriber(wait_subscriber, stop):
            log("warn", f"no subscriber on /scan after {wait_subscriber:.0f} s: playing anyway")
        stats = player.play(recording, config, rate=rate, loop=loop, sync=sync,
                            sync_timeout=sync_timeout, stop=stop, progress=progress)
    finally:
        player.close()
    return stats.to_dict()
