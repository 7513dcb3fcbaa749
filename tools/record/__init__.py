"""Recording fleet traffic: ``adacov record`` to MCAP, the MCAP writer and reader, Foxglove."""
