"""Configs shipped with adacov: scenarios, robot and fleet templates, zenoh json5, the systemd unit.

Read them with ``adacov.runtime.config.shipped(...)`` (importlib.resources); ``adacov config list``
and ``adacov config show NAME`` copy one out to edit."""
