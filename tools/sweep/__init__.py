"""``adacov sweep``: a grid of scenario parameters x seeds, in parallel, resumable."""
