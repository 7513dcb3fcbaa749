"""Operator and developer tools: the ``adacov`` command line and its subcommands."""
