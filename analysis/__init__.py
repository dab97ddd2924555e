"""Analysis of `ipp.sweep` results: load the Parquet records, resample, confidence bands, claims, figures, reports.

Installed with ipp as ``ipp_analysis`` (``ipp figures|claims|report|view|ablation|beyond|dispatch``); from the
repository root also ``python -m analysis.<module>``. Its imports are relative, so both names work. Reads Parquet
only and imports nothing from `ipp` (no planner is ever re-run here):

- `analysis.files`    a results folder's trial files, their metadata, a trial's aux files (maps, path, mesh)
- `analysis.settings` a trial's settings as grouping and pairing see them (pair keys, arms_agree)
- `analysis.load`     results dir → records table with settings labels and notes (re-exports files and settings)
- `analysis.arms`     which planners / priors a folder compares, their order, colours and pairs
- `analysis.stats`    zero-order-hold resampling, Student-t bands, the summary table, paired differences
- `analysis.robust`   stratified bootstrap, interquartile mean, probability of improvement
- `analysis.tables`   the summary as Markdown
- `analysis.claims`   the paper's claims with verdicts (`analysis.beyond_claims`: the fleet and learning claims)
- `analysis.figures`  Fig. 4/6/8-style curves, Fig. 5/7-style 3D maps
- `analysis.report`, `analysis.view`  the HTML sweep report and trial viewer
- `analysis.ablation`, `analysis.beyond`, `analysis.dispatch`  the ablation, fleet/learn tables, folder comparison
- `analysis.cli`      what every command shares: ``main(argv) -> int``, one-line errors (exit 2), atomic outputs
"""
