"""Controllers: what chooses the joint targets of an episode, step by step.

A controller sees the environment (the expert uses its privileged state; a learned policy
reads the camera frames it needs through `env.frames()`, which renders them only then), and returns the command for this step as an `ActionChunk`, plus the
perception outputs it computed on the way (a learned policy encodes its camera's frame;
those outputs are what the episode records). Policy names: "expert", or
"bc:<checkpoint.pt>" for a behaviour-cloning policy (`pipelines.models.bc`; "bc-ensemble:
<checkpoint.pt>[@k]" executes its chunks with temporal ensembling), and study B's
macro-push controllers "random-push[@seed]", "plan:<transition.pt>[@seed]" and
"rl:<agent.pt>" (`pipelines.latent_controllers`).
"""

from __future__ import annotations

import pathlib
from typing import TYPE_CHECKING, Protocol

from pipelines.errors import UsageError
from pipelines.sim.task import ActionChunk

if TYPE_CHECKING:
    from pipelines.encoders import PerceptionOutput
    from pipelines.sim.env import PandaTaskEnv


class Controller(Protocol):
    """Chooses each step's command.

    Attributes:
        name: The policy name recorded in the episode ("expert", "bc:slots/seed0").
        encoder: The encoder whose outputs it records, or None.
    """

    name: str
    encoder: str | None

    def reset(self, env: PandaTaskEnv) -> None:
        """Called after every environment reset."""

    def act(self, env: PandaTaskEnv) -> tuple[ActionChunk, PerceptionOutput | None]:
        """The command for the current step, and the perception outputs to record."""


class ExpertController:
    """The task's scripted expert (privileged simulation state)."""

    name = "expert"
    encoder = None

    def __init__(self) -> None:
        self._expert = None

    def reset(self, env: PandaTaskEnv) -> None:
        self._expert = env.expert()

    def act(self, env: PandaTaskEnv) -> tuple[ActionChunk, None]:
        assert self._expert is not None, "reset was not called"
        return self._expert.act(env.physics, env.step_index), None


def make_controller(policy: str) -> Controller:
    """The controller a policy name describes: "expert" or "bc:<checkpoint.pt>".

    Raises:
        ValueError: Unknown policy name; CheckpointError for a bad checkpoint.
    """
    if policy == "expert":
        return ExpertController()
    kind, sep, path = policy.partition(":")
    if kind == "bc" and sep and path:
        from pipelines.bc_controller import BCController

        return BCController(pathlib.Path(path))
    if kind == "bc-ensemble" and sep and path:
        from pipelines.bc_controller import BCController

        head, at, every = path.rpartition("@")
        if at and every.isdigit() and int(every) >= 1:
            return BCController(pathlib.Path(head), replan=int(every), ensemble=True)
        return BCController(pathlib.Path(path), ensemble=True)
    from pipelines.latent_controllers import make_macro_controller

    macro = make_macro_controller(policy)
    if macro is not None:
        return macro
    raise UsageError(f"unknown policy {policy!r} (known: expert, bc:<checkpoint.pt>, bc-ensemble:<checkpoint.pt>[@k], "
                     "random-push[@seed], "
                     "plan:<transition.pt>[@seed], plan-oracle[@seed], rl:<agent.pt>)")
