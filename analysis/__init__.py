"""rolldeck analysis: replay (the one reading path for recordings), info and check.

Analysis never imports the sim, torch models or the viewer: it scores what was recorded.
"""

from analysis.errors import AnalysisError as AnalysisError
from analysis.replay import Episode as Episode
from analysis.replay import Run as Run
from analysis.replay import open_episode as open_episode
from analysis.replay import open_run as open_run
