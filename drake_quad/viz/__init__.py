"""Pictures of a flight: the Meshcat scene and replays, plots."""
