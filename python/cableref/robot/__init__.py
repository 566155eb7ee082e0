"""The robot face: the robot model (IK and FK in the Rust core), rotations and trajectories."""

from cableref.robot.model import FkSolution, IkDetails, Robot

__all__ = ["FkSolution", "IkDetails", "Robot"]
