"""What the vehicle should do: paths, time laws, min snap, flatness, reference sources, the tracking reference."""
