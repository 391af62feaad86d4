"""The controller's models of the disturbance, by name.

"output": a constant offset d on the measured position (the paper's, eq. (7));
"input": a constant force on the body, world frame (beyond the paper);
"none": no disturbance model, no observer.

Target selection, the tracking reference and the scenario all take one of these.
"""

__all__ = ["DISTURBANCE_MODELS"]

DISTURBANCE_MODELS = ("output", "input", "none")
