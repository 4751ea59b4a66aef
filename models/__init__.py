"""Robot models: state layout, true dynamics, the safety output and the input polytope.

Groundwork for the model seam (issue 11): pure, vectorised numpy (arrays of shape (N, ...)
in, arrays out), no I/O. Not yet wired into the world or the robots, which still use the
double integrator directly (world/physics.py, agents/hocbf.py); see models/base.py for the
interface they will go through.
"""

from hocbf_swarm.models.base import MODELS, RobotModel, model_named

__all__ = ["MODELS", "RobotModel", "model_named"]
