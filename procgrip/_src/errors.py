"""Errors raised for bad gripper input."""


class GripperError(ValueError):
    """A gripper description is invalid (bad file, bad joint names, fingers that do not move, units...)."""
