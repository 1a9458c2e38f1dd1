"""Figures of scored logs: the plotly dashboard (:mod:`.dashboard`, :mod:`.panels`) and rerun timelines
(:mod:`.timeline`).

Imported on use; plotly and rerun load only when a figure or a recording is made.
"""
