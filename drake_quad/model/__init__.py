"""The quadrotor: parameters, state names, dynamics, the plant, its linear models."""
