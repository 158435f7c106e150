"""Errors raised by the simulated tasks."""


class SimError(Exception):
    """Base class of every sim error."""


class ConfigError(SimError, ValueError):
    """A task configuration value is invalid; the message names the field and value."""
