"""``adacov demo``: a loopback fleet on 127.0.0.1 (router + daemons), its live view, its summary."""
