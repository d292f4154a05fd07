"""The jobs the command line runs, one module each, above the library: ``localize``
(replay a recording), ``ab`` (with and without the mirror stage), ``simulate`` (a scene into a
recording), ``mapping`` (``mcl map build``), ``diagnose`` (``mcl diagnose``). Each takes paths
and a Config and writes its output folder; none prints or exits (the CLI does)."""
