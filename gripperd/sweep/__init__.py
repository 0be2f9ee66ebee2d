"""Sweeps: one scenario over a grid of configuration values and seeds (``gripperd sweep``).

``grid`` (the runs), ``task`` (one run, in a worker), ``pools`` (local processes or a
Dask cluster), ``results`` (``results.csv``, resuming), ``summary`` (``summary.md``,
plots), ``sweep`` (the whole).  docs/sweep.md.
"""
