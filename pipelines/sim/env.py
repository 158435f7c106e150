"""The gymnasium environment around a Panda task (`rolldeck/Pour-v0`, `rolldeck/Push-v0`, ...).

Observation: joint state and, per camera, RGB and depth. The info dict carries the true
segmentation per camera, the reward terms, events, success and the sim time.
Action: 7 arm joint-position targets (rad) and the gripper opening (m).

Images are rendered when first read, and only the passes read (`pipelines.sim.step_images`):
a step nobody looks at costs physics alone.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from pipelines.sim import panda
from pipelines.sim.cameras import CameraRig
from pipelines.sim.config import TaskConfig, default_config
from pipelines.sim.panda import PandaPhysics
from pipelines.sim.registration import register_envs as register_envs  # noqa: F401 (old home)
from pipelines.sim.scene import segmentation_lut
from pipelines.sim.step_images import FrameCache
from pipelines.sim.task import Expert, make_task
from recorder.records import BodyPoses, CameraFrame, CameraInfo, ObjectInfo, SceneBundle


class PandaTaskEnv(gym.Env):
    """A Panda task as a gymnasium environment.

    Args:
        config: The task configuration; None for the task's default.
        render_mode: None or "rgb_array" (returns the first camera's RGB).
        **overrides: Fields replacing those of `config` (e.g. resolution=64).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self, config: TaskConfig | None = None, render_mode: str | None = None, **overrides: Any
    ) -> None:
        if config is None:
            config = default_config(overrides.pop("task", "pour"), **overrides)
        elif overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        self.render_mode = render_mode
        self.task = make_task(config)
        self.scene_xml = self.task.scene()
        self.model = self.scene_xml.compile()
        self.data = mujoco.MjData(self.model)
        self.physics = PandaPhysics(self.model, self.data)
        self._seg_lut = segmentation_lut(self.model, self.scene_xml.objects)
        self._rig = CameraRig(self.model, config, self._seg_lut)
        self._substeps = max(1, int(round(1.0 / (config.control_hz * self.model.opt.timestep))))
        self._step = 0
        self.images = FrameCache(lambda cam, passes: self._rig.render_passes(self.data, cam, passes),
                                 self._rig.passes())
        self._t0_ns = 0
        self.metadata = {**self.metadata, "render_fps": config.control_hz}

        res = config.resolution
        images = {
            cam: gym.spaces.Dict(
                {
                    "rgb": gym.spaces.Box(0, 255, (res, res, 3), np.uint8),
                    **(
                        {"depth": gym.spaces.Box(0.0, np.inf, (res, res), np.float32)}
                        if config.depth
                        else {}
                    ),
                }
            )
            for cam in config.cameras
        }
        self.observation_space = gym.spaces.Dict(
            {
                "joint_pos": gym.spaces.Box(-np.inf, np.inf, (7,), np.float64),
                "joint_vel": gym.spaces.Box(-np.inf, np.inf, (7,), np.float64),
                "gripper": gym.spaces.Box(0.0, panda.GRIPPER_MAX, (1,), np.float64),
                "images": gym.spaces.Dict(images),
            }
        )
        low = np.concatenate([self.model.actuator_ctrlrange[:7, 0], [0.0]])
        high = np.concatenate([self.model.actuator_ctrlrange[:7, 1], [panda.GRIPPER_MAX]])
        self.action_space = gym.spaces.Box(low, high, dtype=np.float64)

    # -- gymnasium API -----------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        self.images.clear()  # before the state changes: images still wanted are rendered now
        mujoco.mj_resetData(self.model, self.data)
        self.task.initialize_episode(self.physics, self.np_random)
        # Derived quantities (body poses, contacts) must match the state the task set:
        # experts read them, and without this a later mj_kinematics (e.g. camera_infos when
        # recording) changed what they read, so a recorded rollout differed from an unrecorded one.
        mujoco.mj_forward(self.model, self.data)
        self._t0_ns = int(round(self.data.time * 1e9))
        self._step = 0
        evaluation = self.task.evaluate(self.physics)
        return self._observe(), self._info(evaluation)

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=float)
        if action.shape != (8,):
            raise ValueError(f"action must have shape (8,), got {action.shape}")
        self.images.clear()
        self.physics.set_command(action[:7], float(action[7]))
        for _ in range(self._substeps):
            mujoco.mj_step(self.model, self.data)
        self._step += 1
        evaluation = self.task.evaluate(self.physics)
        truncated = self._step >= self.config.max_steps
        obs = self._observe()
        return obs, float(evaluation.reward), False, truncated, self._info(evaluation)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.frames(passes=("rgb",))[0].rgb

    def close(self) -> None:
        self._rig.close()

    # -- what the recorder needs ---------------------------------------------------------
    @property
    def step_index(self) -> int:
        """Control steps taken since reset."""
        return self._step

    @property
    def sim_time_ns(self) -> int:
        """Simulation time since the episode started, integer nanoseconds."""
        return int(round(self.data.time * 1e9)) - self._t0_ns

    def frames(self, *, passes: tuple[str, ...] | None = None) -> list[CameraFrame]:
        """The camera frames of the current state, rendered now if not yet (each pass at most
        once per step). `passes`: which of the configured "rgb", "depth", "segmentation" to
        render (default all); RGB is always included."""
        want = self.images.available if passes is None else ("rgb", *passes)
        frames = []
        for cam in self.config.cameras:
            got = self.images.get(cam, want)
            frames.append(CameraFrame(camera=cam, rgb=got["rgb"], depth=got.get("depth"),
                                      segmentation=got.get("segmentation")))
        return frames

    def render_state(self, data: mujoco.MjData, camera: str, passes: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Renders `passes` of `camera` for another state of this model (a scratch `MjData`,
        e.g. a goal arrangement); the episode's own images are untouched."""
        return self._rig.render_passes(data, camera, passes)

    def expert(self) -> Expert:
        """The task's scripted expert for the episode just reset."""
        return self.task.make_expert(self.physics, self.np_random)

    def object_infos(self) -> tuple[ObjectInfo, ...]:
        """Every object instance of the episode, with the segmentation id its pixels carry."""
        from recorder.records import FIRST_OBJECT_ID

        return tuple(
            ObjectInfo(
                instance_id=FIRST_OBJECT_ID + i,
                name=spec.name,
                kind=spec.kind.name,
                kind_id=spec.kind.kind_id,
                affordances=spec.kind.affordances,
                rgba=spec.colour,
            )
            for i, spec in self.task.present_objects(self.scene_xml)
        )

    def camera_infos(self) -> tuple[CameraInfo, ...]:
        """Intrinsics and poses of the configured cameras."""
        mujoco.mj_kinematics(self.model, self.data)
        return tuple(self._rig.camera_info(self.data, cam) for cam in self.config.cameras)

    def body_names(self) -> tuple[str, ...]:
        """Bodies whose poses are recorded: every named body but the world."""
        return tuple(self.model.body(i).name for i in range(1, self.model.nbody))

    def body_poses(self) -> BodyPoses:
        """World poses of `body_names()` now."""
        return BodyPoses(position=self.data.xpos[1:].copy(), wxyz=self.data.xquat[1:].copy())

    def scene_bundle(self) -> SceneBundle:
        """The episode's scene as a viewer rebuilds it: collision meshes stand in for visual
        ones."""
        return SceneBundle(
            mjcf_xml=self.task.episode_scene(self.scene_xml).viewer_xml(),
            assets=self.scene_xml.assets(mesh="collision"),
            body_names=self.body_names(),
        )

    # -- internals -----------------------------------------------------------------------
    def _observe(self) -> dict[str, Any]:
        images = self.images.step_images(self.config.cameras, ("rgb", "depth"), dict)
        return {
            "joint_pos": self.physics.joint_pos(),
            "joint_vel": self.physics.joint_vel(),
            "gripper": np.array([self.physics.gripper_opening()]),
            "images": images,
        }

    def _info(self, evaluation: Any) -> dict[str, Any]:
        return {
            "step": self._step,
            "sim_time_ns": self.sim_time_ns,
            "reward": float(evaluation.reward),
            "success": evaluation.success,
            "reward_terms": dict(evaluation.terms),
            "events": tuple(evaluation.events),
            "segmentation": self.images.step_images(self.config.cameras, ("segmentation",),
                                                    lambda got: got.get("segmentation")),
            "task": self.task.facts(),
        }
