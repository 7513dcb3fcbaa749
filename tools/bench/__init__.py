"""``adacov bench``: measured numbers (tick cost, accuracy, ARCOS parser and client, fleet)."""
