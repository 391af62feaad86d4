"""How a flight went: metrics, path metrics, the verdict."""
