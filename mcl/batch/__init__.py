"""``mcl batch``: recordings x configs x seeds x jobs on Dask distributed, one table at the end.

* :mod:`.manifest`: read and check the manifest YAML (typed errors naming the key);
* :mod:`.cells`: the cells of a manifest, their output folders and content keys (resume);
* :mod:`.run`: the Dask driver (a LocalCluster by default, or an existing scheduler); the only
  module that imports Dask;
* :mod:`.report`: ``results.csv`` and ``report.md`` with its figures.

The job that runs one cell on a worker, and the job that ties the pieces together, are in
:mod:`mcl.jobs.batch` (this package does not import the jobs).
"""
