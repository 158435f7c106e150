"""Re-simulating a recorded episode from its seed and config, compared with the recording.

The check behind `tests/pipelines/test_fixture_resim.py` (and anyone asking "does this
recording still reproduce?"). The tolerance depends on what produced the recording: with
the versions and the CPU of `recorder.provenance.SIMULATED` equal to this process's, a re-simulation
must match to `SAME_VERSIONS`; when any differs (or the file predates provenance), a
one-line notice names the differences and `CROSS_VERSIONS` applies.

How the tolerances were decided (2026-12-16, this project's 2-core x86_64 machines, the five
fixture episodes recorded with mujoco 4.1.0): re-simulated with the same versions every
trajectory repeats bit for bit (largest joint difference 0.0). Re-simulated with mujoco
4.0.1 (numpy 2.4.6 both), the largest joint difference was 2.6e-5 / 4.6e-5 rad (pour),
3.9e-5 (pour_perception), 4.5e-12 (push, 1 object) and 2.75e-3 rad (push, 3 objects: a
closed-loop expert over 281 steps of contacts); the sphere events moved by a step in all
three pour episodes, and pour_perception's final reward changed by 16.7 (2 of 12 spheres),
push_3obj's by 0.27. So across versions the robot's trajectory is compared (to 1e-2 rad,
3.6x the largest difference seen) and success must agree, but events and rewards are only
reported: which step a sphere lands in is not reproducible across MuJoCo releases.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from analysis.replay import open_episode
from pipelines import rollout
from pipelines.errors import PipelineError
from pipelines.sim.config import TaskConfig
from pipelines.sim.env import PandaTaskEnv
from recorder import provenance as prov
from recorder.run import read_manifest


@dataclasses.dataclass(frozen=True)
class Tolerance:
    """How close a re-simulation must come to its recording.

    Attributes:
        joint_pos_rad: Largest allowed |joint angle difference| at any step, rad.
        reward: Largest allowed |final reward difference|; None: reported, not compared.
        events_equal: Every step's events must be the same.
    """

    joint_pos_rad: float
    reward: float | None
    events_equal: bool


SAME_VERSIONS = Tolerance(joint_pos_rad=1e-6, reward=1e-6, events_equal=True)
"""Same Python, mujoco, numpy, torch, protobuf, mcap and CPU: the trajectory repeats
(measured bit for bit; another CPU is not: see `recorder.provenance.SIMULATED`)."""
CROSS_VERSIONS = Tolerance(joint_pos_rad=1e-2, reward=None, events_equal=False)
"""Any of those differs: the robot's path within 1e-2 rad and the same success (see above)."""


@dataclasses.dataclass(frozen=True)
class ResimResult:
    """A re-simulation compared with its recording.

    Attributes:
        path: The recorded episode.
        differences: What differs between the recording's provenance and this process's
            ("mujoco 4.0.1 -> 4.1.0"); empty when the same versions made it.
        tolerance: The tolerance that applied.
        max_joint_diff_rad: Largest |joint angle difference| over all steps.
        reward_diff: |final reward difference|.
        length_equal: Same number of steps.
        success_equal: Same final success.
        first_event_mismatch: First step whose events differ, or None.
    """

    path: Path
    differences: tuple[str, ...]
    tolerance: Tolerance
    max_joint_diff_rad: float
    reward_diff: float
    length_equal: bool
    success_equal: bool
    first_event_mismatch: int | None

    @property
    def ok(self) -> bool:
        """True if the re-simulation is within the tolerance that applies."""
        tol = self.tolerance
        return (self.length_equal and self.success_equal
                and self.max_joint_diff_rad <= tol.joint_pos_rad
                and (tol.reward is None or self.reward_diff <= tol.reward)
                and (self.first_event_mismatch is None or not tol.events_equal))  # fmt: skip

    def notice(self) -> str | None:
        """One line naming the version differences and the tolerance used, or None."""
        if not self.differences:
            return None
        return (f"{self.path}: recorded with other versions ({', '.join(self.differences)}); "
                f"comparing within the cross-version tolerance: joints "
                f"{self.tolerance.joint_pos_rad:g} rad, same success, events and reward "
                f"reported only (reward differs by {self.reward_diff:.3g})")  # fmt: skip


def resimulate(path: str | Path) -> ResimResult:
    """Re-runs a recorded expert episode from its run's task config and its seed.

    Args:
        path: A finished episode inside a run folder (its `run.json` holds the config).

    Raises:
        RecorderError: The episode or its manifest is unreadable.
        ValueError: The episode was not recorded by the expert (other policies need their
            checkpoints and are not re-simulated here).
    """
    path = Path(path)
    manifest = read_manifest(path.parent)
    with open_episode(path) as ep:
        if ep.info.policy != "expert":
            raise PipelineError(f"{path}: policy {ep.info.policy!r}; only expert episodes re-simulate")
        recorded_steps = list(ep.steps())
        recorded_reward = float(ep.summary.reward) if ep.summary else float("nan")
        recorded_success = bool(ep.summary.success) if ep.summary else None
        recorded_prov = ep.provenance or manifest.get("provenance")
        seed = ep.info.seed
    differences = tuple(prov.differences(recorded_prov, prov.provenance(), keys=prov.SIMULATED))
    env = PandaTaskEnv(TaskConfig.from_dict(manifest["config"]["task_config"]))
    steps: list = []
    try:
        result = rollout.run_episode(env, seed=seed, on_step=steps.append)
    finally:
        env.close()
    n = min(len(steps), len(recorded_steps))
    joints = [np.max(np.abs(np.asarray(a.joint_pos) - np.asarray(b.joint_pos)))
              for a, b in zip(steps[:n], recorded_steps[:n], strict=True)]  # fmt: skip
    mismatch = next((i for i in range(n) if steps[i].events != recorded_steps[i].events), None)
    return ResimResult(
        path=path,
        differences=differences,
        tolerance=CROSS_VERSIONS if differences else SAME_VERSIONS,
        max_joint_diff_rad=float(max(joints, default=0.0)),
        reward_diff=abs(float(result.summary.reward) - recorded_reward),
        length_equal=len(steps) == len(recorded_steps),
        success_equal=bool(result.summary.success) == recorded_success,
        first_event_mismatch=mismatch,
    )
