"""The recorder's exception hierarchy.

Every message is one line that names the offending path or value, so the CLI can print
it as is.
"""


class RecorderError(Exception):
    """Base class of every recorder error."""


class NotAnEpisodeError(RecorderError):
    """The file is not a rolldeck episode: not MCAP, or MCAP without rolldeck metadata."""


class CorruptEpisodeError(RecorderError):
    """The file is a damaged MCAP: truncated, bad CRC, unreadable record or message."""


class IncompleteEpisodeError(RecorderError):
    """The episode never closed (no summary), where a complete one is required."""


class SchemaVersionError(RecorderError):
    """The file was written with a schema version this code does not know."""


class RunDirError(RecorderError):
    """A run folder cannot be used: another run's, not empty, or its episode exists."""


class ManifestError(RecorderError):
    """A run manifest (`run.json`) is missing, unreadable or of an unknown version."""


class WriterStateError(RecorderError):
    """A writer was used after it was finished or closed."""


class UnknownTopicError(RecorderError):
    """A topic that is not part of the episode format (`recorder.topics`) was to be decoded."""


class FolderLockedError(RecorderError):
    """Another process is writing the folder (or output) this one was to write."""
