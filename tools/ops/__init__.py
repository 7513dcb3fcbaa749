"""Operating a fleet: monitor, fleet commands, router, probe, ARCOS emulator, shipped configs.

The observer and the fleet view here are shared by the monitor and the demo."""
