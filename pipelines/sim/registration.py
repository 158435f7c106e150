"""Gymnasium ids of the Panda tasks, registered when `pipelines.sim` is imported.

Registration names the entry point as a string, so it costs a gymnasium import and no
MuJoCo: `import pipelines.sim; gymnasium.make("rolldeck/Pour-v0")` works, as it does for
gymnasium-robotics.
"""

from __future__ import annotations

import gymnasium as gym

ENV_IDS: dict[str, str] = {
    "rolldeck/Pour-v0": "pour",
    "rolldeck/Push-v0": "push",
    "rolldeck/PourHard-v0": "pour-hard",
    "rolldeck/Act-v0": "act",
}
"""Gymnasium id -> task name."""
MACRO_ENV_IDS: dict[str, str] = {"rolldeck/PushMacro-v0": "pipelines.sim.push_macro:PushMacroEnv"}
"""Gymnasium ids of macro-action environments -> their entry points."""


def register_envs() -> None:
    """Registers every id of `ENV_IDS` and `MACRO_ENV_IDS` with gymnasium (idempotent)."""
    for env_id, task in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="pipelines.sim.env:PandaTaskEnv",
                kwargs={"task": task},
                disable_env_checker=True,
            )
    for env_id, entry_point in MACRO_ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, disable_env_checker=True)
