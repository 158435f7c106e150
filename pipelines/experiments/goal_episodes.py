"""One-step episodes of push episodes' goal arrangements (study B's goal images).

For every push episode, an episode with the same index and seed (so the same `goal_xy`):
reset, objects moved to their goals (`PushTask.set_goal_state`), the arm swung out of the
camera's view (at its home pose it would hide goals near the table centre), one frame
rendered and recorded.
"""

from __future__ import annotations

import pathlib

import mujoco
import numpy as np

from analysis.studies.manifest import VAE_OBJECTS
from pipelines.rollout import scene_parts
from pipelines.sim.cameras import CameraRig
from pipelines.sim.config import TaskConfig
from pipelines.sim.env import PandaTaskEnv
from pipelines.sim.panda import ARM_JOINTS
from pipelines.sim.push import ARM_AWAY
from pipelines.sim.scene import segmentation_lut
from recorder.mcap_sink import EpisodeWriter
from recorder.records import EpisodeInfo, EpisodeSummary, Step
from recorder.run import RunWriter


def record_goals(out: pathlib.Path, config: TaskConfig, *, episodes: int, seed: int,
                 experiment: str = VAE_OBJECTS, role: str = "goal") -> None:
    """One-step episodes 0..episodes-1 (seed + i) of the goal arrangement (skips finished ones)."""
    writer = RunWriter(out, {"task_config": config.as_dict(), "policy": "goal-state", "episodes": episodes,
                             "seed": seed, "experiment": experiment, "role": role}, resume=True)
    missing = writer.missing(episodes)
    if not missing:
        return
    env = PandaTaskEnv(config)
    rig = CameraRig(env.model, env.config, segmentation_lut(env.model, env.scene_xml.objects))
    try:
        for i in missing:
            _, info = env.reset(seed=seed + i)
            env.task.set_goal_state(env.physics)  # type: ignore[attr-defined]
            env.physics.set_joint_pos(ARM_AWAY)
            mujoco.mj_forward(env.model, env.data)
            evaluation = env.task.evaluate(env.physics)
            physics = env.physics
            episode = EpisodeInfo(
                task=config.task, seed=seed + i, policy="goal-state", episode_index=i, control_hz=config.control_hz,
                config={**config.as_dict(), "task_facts": info["task"],
                        "goal_view": "objects at goal_xy (yaw 0), arm swung out of the camera's view"},
                objects=env.object_infos(), cameras=env.camera_infos(), joint_names=ARM_JOINTS)
            step = Step(index=0, sim_time_ns=0, joint_pos=physics.joint_pos(), joint_vel=physics.joint_vel(),
                        gripper=physics.gripper_opening(), action=np.zeros(8), action_chunk=None,
                        reward=float(evaluation.reward), reward_terms=dict(evaluation.terms))
            summary = EpisodeSummary(success=evaluation.success, reward=float(evaluation.reward), length=1,
                                     terminated=True)
            scene = env.scene_bundle()
            with EpisodeWriter(writer.episode_path(i), episode, scene, image_format="png",
                               meshes=scene_parts(scene)) as w:
                w.write_step(step, env.body_poses(), rig.render_all(env.data))
                w.finish(summary)
            writer.add_episode(i, summary, seed + i)
    finally:
        rig.close()
        env.close()
