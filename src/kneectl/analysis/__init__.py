"""Analysis layer: whole-recording pipelines, reports, plots and validation on real data.

Sits above the control layers and may use the analysis extras (scipy, matplotlib, pyarrow).
"""
