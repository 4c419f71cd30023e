"""Stage 1 of the pipeline: the flexible-joint robot model (Pinocchio link dynamics, joint
stiffness K and motor inertia B)."""

from .robot import Robot

__all__ = ["Robot"]
