"""``mcl``'s entry point: parse, check the paths, run the command; library errors become one
line on stderr and exit code 2 (set MCL_DEBUG=1 for a traceback)."""

from __future__ import annotations

import os
import sys

from .common import EXIT_BAD_INPUT, CliError
from .parser import POSE_OPTIONS, build_parser
from .paths import check_paths


def _resolve_seed_arg(args) -> None:
    """``--seed``: negative means "draw one" (nav2's random_seed -1); resolved here so the
    seed used is the one recorded."""
    if getattr(args, "seed", None) is not None and args.command == "simulate":
        from ..config import seed_value

        args.seed = seed_value(args.seed, "--seed")


def _os_error_line(e: OSError) -> str:
    where = f" {e.filename}" if getattr(e, "filename", None) else ""
    return f"cannot access{where}: {e.strerror or e}"


def _join_negative_values(argv: list[str]) -> list[str]:
    """argparse takes "-1.0,2,0" for an option: glue such values to their option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in POSE_OPTIONS and i + 1 < len(argv) and argv[i + 1][:1] == "-" and \
                argv[i + 1][1:2].replace(".", "").isdigit():
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text or type(e).__name__


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(_join_negative_values(argv))
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    from ..errors import MclError

    try:
        check_paths(args)
        _resolve_seed_arg(args)
        return int(args.func(args) or 0)
    except (MclError, CliError) as e:
        if os.environ.get("MCL_DEBUG"):
            raise
        print(f"mcl {args.command}: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        if os.environ.get("MCL_DEBUG"):
            raise
        print(f"mcl {args.command}: error: out of memory (fewer particles or candidates, a "
              f"smaller map?)", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (UnicodeDecodeError, RecursionError) as e:  # an input file (e.g. mirrors.json)
        if os.environ.get("MCL_DEBUG"):
            raise
        why = ("an input file is not UTF-8 text" if isinstance(e, UnicodeDecodeError)
               else "an input file is nested too deeply to read")
        print(f"mcl {args.command}: error: {why} ({_one_line(e)})", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as e:
        # SIGINT, or SIGTERM/SIGHUP turned into RunInterrupted by a job (results written)
        signum = getattr(e, "signum", 2)
        print(f"mcl {args.command}: interrupted", file=sys.stderr)
        return 128 + signum
    except BrokenPipeError:
        # stdout closed by the reader (``mcl ... | head``): the results are written already;
        # point stdout at devnull so the interpreter's final flush does not fail again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as e:  # a file the user named, a full disk, a permission, mid-run
        if os.environ.get("MCL_DEBUG"):
            raise
        print(f"mcl {args.command}: error: {_os_error_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as e:  # a bug: still one line, the traceback on request
        if os.environ.get("MCL_DEBUG"):
            raise
        print(f"mcl {args.command}: internal error: {type(e).__name__}: {e} "
              f"(set MCL_DEBUG=1 for a traceback)", file=sys.stderr)
        return 1
