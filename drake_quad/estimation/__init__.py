"""What the controller knows: the measured output and the disturbance observers."""
