"""rolldeck viewer: the viser web app (episode browser, 3D scene, timeline, panels, plots).

Reads recordings only through `analysis.replay`; rebuilds the 3D scene from the recorded
MJCF (`viewer.meshes`), never from the sim package. The app (`viewer.app.ViewerApp`) and
the Rerun export (`viewer.export_rrd.export_rrd`) are imported from their modules, so the
CLI does not load viser or rerun for other subcommands.
"""

from viewer.errors import EpisodeSelectionError as EpisodeSelectionError
from viewer.errors import ExportError as ExportError
from viewer.errors import PortInUseError as PortInUseError
from viewer.errors import SceneBuildError as SceneBuildError
from viewer.errors import ViewerError as ViewerError
