"""``sweep``: parameter studies on Dask (specs, points, the table, resume) and their figures."""
