"""The paper's synthetic experiments: grids, runner, results store, figures, report.

Needs the ``experiments`` extra (pandas, pyarrow, matplotlib; Dask for clusters).
"""
