"""Many flights: the campaign spec, the runner, the executors, the report."""
