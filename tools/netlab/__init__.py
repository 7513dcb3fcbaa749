"""``adacov netlab``: robots, a router and tools in network namespaces joined by a relay that
loses, delays and partitions (tools/netlab/relay.py)."""
