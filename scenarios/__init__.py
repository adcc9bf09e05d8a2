"""Scenarios: TOML scenario files, the waypoint trajectory generator (truth), the pipeline runner."""
