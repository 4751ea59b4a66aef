"""The world: true physics, the safety and assumption monitors, and the run recorder."""
