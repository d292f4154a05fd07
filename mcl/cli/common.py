"""What the commands share: the usage error, the progress bar, option parsing helpers and
the config built from a command's options."""

from __future__ import annotations

import sys
import time

EXIT_BAD_INPUT = 2



class CliError(Exception):
    """A usage problem found by the CLI itself (exit code 2)."""


def pose_triple(text: str, what: str) -> tuple[float, float, float]:
    import math

    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise CliError(f"{what} must be X,Y,YAW (metres, metres, radians), got '{text}'")
    return vals


class Progress:
    """A progress bar on stderr: redrawn in place on a terminal, a line per 10% otherwise."""

    def __init__(self, label: str, enabled: bool = True, eta: bool = False) -> None:
        self.label = label
        self.enabled = enabled
        self.eta = eta  # append the time left (from the rate so far)
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.last_draw = 0.0
        self.last_decile = -1

    def __call__(self, done: int, total: int | None) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.eta and done == 0:  # the work starts now (after e.g. a cluster start)
            self.t0 = now
        rate = done / max(now - self.t0, 1e-9)
        if total:
            frac = min(done / total, 1.0)
            left = ""
            if self.eta and 0 < done < total:
                s = (total - done) / max(rate, 1e-9)
                left = f" ETA {int(s // 3600)}:{int(s % 3600 // 60):02d}:{int(s % 60):02d}"
            if self.tty:
                if now - self.last_draw < 0.1 and done < total:
                    return
                bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
                sys.stderr.write(f"\r{self.label} [{bar}] {100 * frac:5.1f}% {done}/{total} "
                                 f"{rate:7.{2 if self.eta else 0}f}/s{left}")
            else:
                decile = int(10 * frac)
                if decile == self.last_decile:
                    return
                self.last_decile = decile
                sys.stderr.write(f"{self.label}: {100 * frac:3.0f}% ({done}/{total}, "
                                 f"{rate:.{2 if self.eta else 0}f}/s{left})\n")
        elif self.tty and now - self.last_draw >= 0.1:
            sys.stderr.write(f"\r{self.label}: {done} ({rate:.0f}/s)")
        self.last_draw = now
        sys.stderr.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


def config_from_args(args):
    from ..config import load_config

    overrides: dict[str, dict] = {}
    if getattr(args, "seed", None) is not None:
        overrides.setdefault("particle_filter", {})["random_seed"] = args.seed
    if getattr(args, "threads", None) is not None:
        overrides.setdefault("particle_filter", {})["num_threads"] = args.threads
    if getattr(args, "laser_pose", None):
        overrides.setdefault("recording", {})["laser_pose"] = list(
            pose_triple(args.laser_pose, "--laser-pose"))
    if getattr(args, "scan_topic", None):
        overrides.setdefault("recording", {})["scan_topic"] = args.scan_topic
    return load_config(args.config, overrides or None)
