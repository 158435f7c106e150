"""The viewer's exception hierarchy; every message is one line fit for the CLI."""


class ViewerError(Exception):
    """Base class of every viewer error."""


class SceneBuildError(ViewerError):
    """The recorded scene (MJCF and assets) cannot be turned into meshes."""


class PortInUseError(ViewerError):
    """The port the viewer was asked to bind is taken."""


class EpisodeSelectionError(ViewerError):
    """`--episode` or `--time` names nothing among the given runs."""


class ExportError(ViewerError):
    """A Rerun export cannot be written."""
