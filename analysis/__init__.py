"""Analysis of `ipp.sweep` results: load the Parquet records, resample, confidence bands, figures.

Reads Parquet only and imports nothing from `ipp` (no planner is ever re-run here):

- `analysis.load`    results dir → records table, per-trial metadata, aux files (maps, path, mesh)
- `analysis.stats`   zero-order-hold resampling, Student-t bands, the summary table, paired differences
- `analysis.figures` Fig. 4/6/8-style curves, Fig. 5/7-style 3D maps; CLI `python -m analysis.figures`
"""
