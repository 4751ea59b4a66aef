"""Built-in scenario files (TOML); `swarm run NAME` finds them by name."""
