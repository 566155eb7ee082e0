"""Studies (``cableref study``): many simulated runs over axes, their rows in a Parquet dataset.

``spec`` (the spec file and its cases), ``cases`` (one case: its cell, its run, its row),
``worker`` (the process a case runs in), ``store`` (the dataset), ``runner`` (the local pool or a
Dask cluster), ``surrogate`` (the fitted pose sensor). Imported by module, not from here: the
worker process loads only what a case needs.
"""
