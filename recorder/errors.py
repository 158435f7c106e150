"""The recorder's exception hierarchy."""


class RecorderError(Exception):
    """Base class of every recorder error."""
