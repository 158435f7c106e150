"""rolldeck pipelines: sim tasks, models, training, rollouts, experiments, CLI.

Importing it selects MuJoCo's headless EGL renderer unless MUJOCO_GL is already set, so
import `pipelines` before `mujoco`.
"""

import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])
