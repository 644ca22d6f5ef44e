"""Errors raised for bad object input."""


class ObjectError(ValueError):
    """An object cannot be built (missing or empty file, NaN vertices, millimetres, zero volume...)."""
