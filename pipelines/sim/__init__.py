"""Simulated Franka Panda tasks (MuJoCo) with a gymnasium API.

Importing this package selects MuJoCo's headless EGL renderer unless MUJOCO_GL is set.
"""

import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

from pipelines.sim.config import TaskConfig as TaskConfig  # noqa: E402
from pipelines.sim.config import default_config as default_config  # noqa: E402
from pipelines.sim.errors import ConfigError as ConfigError  # noqa: E402
from pipelines.sim.errors import SimError as SimError  # noqa: E402
