"""adacov onboard runtime: the coverage algorithm (``runtime.coverage``) and the shell around it."""
