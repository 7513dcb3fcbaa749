"""Plots: the paper's figures from a run trace or a recording (``adacov plot``)."""
