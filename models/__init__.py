"""Robot models: state layout, true dynamics, the safety output and the input polytope.

Pure, vectorised numpy (arrays of shape (N, ...) in, arrays out), no I/O. The world steps
every robot through its model (models/fleet.py); the robots build their barrier rows and
their QP from it. models/base.py is the interface, models/config.py builds a scenario's
models; the double integrator (3.35) is one model among the others.
"""

from hocbf_swarm.models.base import RobotModel, model_class, model_named

__all__ = ["RobotModel", "model_class", "model_named"]
