"""Command line: ``mcl localize | simulate | map | evaluate | diagnose | ab | batch | node |
play``. Thin: parse, build the config, call one job in mcl.jobs, report. Heavy imports happen
inside the commands so ``--help`` is instant. Library errors become one line on stderr and exit
code 2 (set MCL_DEBUG=1 for a traceback).

- common.py: the usage error, the progress bar, the config from a command's options
- commands.py: the file commands; live.py: ``node`` and ``play``
- parser.py: the argument parser; paths.py: path checks; main.py: the entry point
"""

from .common import EXIT_BAD_INPUT, CliError, Progress
from .main import main
from .parser import build_parser
from .paths import check_paths

__all__ = ["EXIT_BAD_INPUT", "CliError", "Progress", "build_parser", "check_paths", "main"]
