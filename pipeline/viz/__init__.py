"""Figures: top-down scene views (:mod:`pipeline.viz.topdown`) and heatmaps."""
