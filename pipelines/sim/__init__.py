"""Simulated Franka Panda tasks (MuJoCo) with a gymnasium API.

Importing this package selects MuJoCo's headless EGL renderer unless MUJOCO_GL is set, and
registers the gymnasium ids `rolldeck/Pour-v0`, `rolldeck/Push-v0`, `rolldeck/PourHard-v0` and
`rolldeck/PushMacro-v0` (one step = one push, `pipelines.sim.push_macro`).
"""

import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

from pipelines.sim.config import TaskConfig as TaskConfig  # noqa: E402
from pipelines.sim.config import default_config as default_config  # noqa: E402
from pipelines.sim.errors import ConfigError as ConfigError  # noqa: E402
from pipelines.sim.errors import SimError as SimError  # noqa: E402
from pipelines.sim.registration import ENV_IDS as ENV_IDS  # noqa: E402
from pipelines.sim.registration import register_envs as register_envs  # noqa: E402

register_envs()
