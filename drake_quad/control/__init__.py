"""The controllers: MPC (config, problem, back ends), LQR, terminal ingredients, constraints,
weights, target selection."""
