"""The analysis package's exception hierarchy."""


class AnalysisError(Exception):
    """Base class of every analysis error."""


class PathNotFoundError(AnalysisError):
    """A path given to replay or a command does not exist."""


class NotARunError(AnalysisError):
    """A folder holds no episodes and no run manifest."""


class LookupFailedError(AnalysisError):
    """A step, time, camera or topic asked for is not in the recording."""
