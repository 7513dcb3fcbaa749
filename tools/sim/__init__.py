"""The in-process simulator: ``adacov sim`` (lock-step robots over a LocalHub), its two-process
split, and the run trace every plot reads."""
