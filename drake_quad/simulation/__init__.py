"""A flight: the Scenario, the closed-loop diagram, its block diagrams."""
