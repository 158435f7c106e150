"""The rollout loop: run a policy in a task environment and record every step.

`pipelines/sim` knows nothing of recording; this loop is where the two meet. One call
records one episode into one MCAP file through `recorder.EpisodeWriter`.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from pipelines.controllers import Controller, make_controller
from pipelines.encoders import Perception, PerceptionOutput
from pipelines.sim.config import TaskConfig
from pipelines.sim.env import PandaTaskEnv
from pipelines.sim.panda import ARM_JOINTS
from recorder.mcap_sink import EpisodeWriter
from recorder.records import BodyPoses, CameraFrame, EpisodeInfo, EpisodeSummary, SceneBundle, Step
from recorder.sink import Sink

if TYPE_CHECKING:
    from recorder.scene_meshes import MeshPart

SinkFactory = Callable[[EpisodeInfo, SceneBundle, "pathlib.Path | None"], Sink]
"""Builds a sink for one episode from its facts, scene and MCAP path (if recorded)."""



@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """What a recorded episode came to.

    Attributes:
        index: Episode index within the run.
        seed: The seed it was reset with.
        summary: Its closing facts.
        path: The finished MCAP file, or None if it was not recorded.
    """

    index: int
    seed: int
    summary: EpisodeSummary
    path: pathlib.Path | None


def _step_record(
    env: PandaTaskEnv,
    info: dict[str, Any],
    reward: float,
    action: np.ndarray,
    chunk: np.ndarray | None,
) -> Step:
    physics = env.physics
    return Step(
        index=env.step_index,
        sim_time_ns=env.sim_time_ns,
        joint_pos=physics.joint_pos(),
        joint_vel=physics.joint_vel(),
        gripper=physics.gripper_opening(),
        action=np.asarray(action, dtype=float),
        action_chunk=chunk,
        reward=float(reward),
        reward_terms=dict(info["reward_terms"]),
        events=tuple(info["events"]),
    )


def _facts(info: dict[str, Any]) -> dict[str, Any]:
    """An env info dict without its lazily rendered segmentation (see `run_episode`)."""
    return {k: v for k, v in info.items() if k != "segmentation"}


def record_step(sinks: Sequence[Sink], step: Step, poses: BodyPoses, frames: Sequence[CameraFrame],
                perception: Perception | None, *, outputs: PerceptionOutput | None = None) -> None:
    """Writes one step to every sink, with perception outputs: `outputs` when given (a
    controller already encoded the frame), else `perception` applied to its camera's frame."""
    out = outputs
    if out is None and perception is not None:
        out = perception(next(f for f in frames if f.camera == perception.camera), step.sim_time_ns)
    for sink in sinks:
        sink.write_step(step, poses, frames)
        if out is not None:
            write_outputs(sink, step.sim_time_ns, out)


def write_outputs(sink: Sink, sim_time_ns: int, out: PerceptionOutput) -> None:
    """Writes one frame's perception outputs (and the slot variants due now) to a sink."""
    if out.slots is not None:
        sink.write_slots(sim_time_ns, out.slots)
    if out.affordances is not None:
        sink.write_affordances(sim_time_ns, out.affordances)
    if out.latent is not None:
        sink.write_latent(sim_time_ns, out.latent)
    for latent in out.latents:
        sink.write_latent(sim_time_ns, latent)
    for variant, time_ns, slot_set in out.variants:
        sink.write_slots(time_ns, slot_set, variant=variant)
    for variant, time_ns, prediction in out.variant_affordances:
        sink.write_affordances(time_ns, prediction, variant=variant)


def scene_parts(scene: SceneBundle) -> tuple[MeshPart, ...]:
    """The recorded scene's meshes (for the episode's `/scene` and a Rerun sink): its MJCF
    compiled from the bundle, as a reader would."""
    import mujoco

    from recorder.scene_meshes import scene_meshes

    model = mujoco.MjModel.from_xml_string(scene.mjcf_xml, dict(scene.assets))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return scene_meshes(model, data, scene.body_names).parts


def rerun_sink_factory(mode: str, target: str | None) -> SinkFactory:
    """A factory of Rerun sinks streaming each episode live (spawn/connect) or saving it
    as `<episode>.rrd` beside its MCAP file (save)."""

    def make(info: EpisodeInfo, scene: SceneBundle, mcap_path: pathlib.Path | None) -> Sink:
        from recorder.rerun_sink import RerunSink

        path = None
        if mode == "save":
            path = pathlib.Path(target) if target else (mcap_path or pathlib.Path("episode.mcap")).with_suffix(".rrd")
        return RerunSink(info, scene, mode=mode, path=path, url=target if mode == "connect" else None,  # type: ignore[arg-type]
                         meshes=scene_parts(scene))

    return make


def run_episode(
    env: PandaTaskEnv,
    *,
    seed: int,
    index: int = 0,
    policy: str | Controller = "expert",
    path: pathlib.Path | None = None,
    image_format: str = "jpeg",
    on_step: Callable[[Step], None] | None = None,
    perception: Perception | None = None,
    extra_sinks: Sequence[SinkFactory] = (),
    frame_every: int = 1,
) -> EpisodeResult:
    """Rolls out one episode, recording it to `path` when given.

    Only what is used is rendered: the frames the recording keeps, and those a learned
    policy looks at (an unrecorded expert rollout renders nothing).

    Args:
        env: The task environment (reused across episodes).
        seed: Reset seed; the same seed and config give the same trajectory.
        index: Episode index within its run.
        policy: A policy name ("expert", "bc:<checkpoint>") or a built Controller.
        path: Destination `.mcap` file, or None to run without recording.
        image_format: RGB encoding in the file, "png" or "jpeg".
        on_step: Called with every recorded step (progress, live sinks).
        perception: Models run on every frame of their camera; their outputs are recorded
            (a controller that encodes frames itself records its own outputs instead).
        extra_sinks: Factories of further sinks (e.g. Rerun) fed the same records.
        frame_every: Record camera frames (and perception outputs) on every k-th step and
            the last one only; every step's state is still recorded. The episode's config
            says so (`frame_every`), and readers show the latest kept frame.

    Raises:
        ValueError: Unknown policy or frame_every < 1.
    """
    if frame_every < 1:
        raise ValueError(f"frame_every must be at least 1, got {frame_every}")
    controller = make_controller(policy) if isinstance(policy, str) else policy
    # The observation is dropped at once: images it holds unread would be rendered (for it)
    # before the next step; frames are read from `env.frames()` only when used.
    info = _facts(env.reset(seed=seed)[1])
    controller.reset(env)
    writer = None
    sinks: list[Sink] = []
    if path is not None or extra_sinks:
        episode = EpisodeInfo(
            task=env.config.task,
            seed=seed,
            policy=controller.name,
            episode_index=index,
            control_hz=env.config.control_hz,
            config={**env.config.as_dict(), "task_facts": info["task"],
                    **({"frame_every": frame_every} if frame_every > 1 else {})},
            objects=env.object_infos(),
            cameras=env.camera_infos(),
            joint_names=ARM_JOINTS,
            encoder=controller.encoder or (None if perception is None else perception.name),
        )
        scene = env.scene_bundle()
        if path is not None:
            writer = EpisodeWriter(path, episode, scene, image_format=image_format,
                                   meshes=scene_parts(scene), background=True)
            sinks.append(writer)
        sinks.extend(factory(episode, scene, path) for factory in extra_sinks)
    try:
        initial_reward = float(info["reward"])
        step = _step_record(env, info, initial_reward, np.zeros(8), None)
        reward, success, terminated, truncated = initial_reward, bool(info["success"]), False, False
        while True:
            done = terminated or truncated
            command, outputs = (None, None) if done else controller.act(env)
            if command is not None and command.events:
                step = dataclasses.replace(step, events=step.events + command.events)
            if sinks:
                # The frames a controller decided from are kept with what it decided.
                keep = done or step.index % frame_every == 0 or outputs is not None or bool(
                    command is not None and command.events)
                record_step(sinks, step, env.body_poses(), env.frames() if keep else (),
                            perception if keep else None, outputs=outputs if keep else None)
            if on_step is not None:
                on_step(step)
            if command is None:
                break
            reward, terminated, truncated, info = env.step(command.action)[1:]
            info = _facts(info)
            success = bool(info["success"])
            step = _step_record(env, info, reward, command.action, command.chunk)
        summary = EpisodeSummary(
            success=success,
            reward=float(reward),
            length=env.step_index + 1,
            terminated=terminated,
            extra={
                "initial_reward": initial_reward,
                **{k: float(v) for k, v in info["reward_terms"].items()},
            },
        )
        rest = perception.flush() if perception is not None else None
        for sink in sinks:
            if rest is not None:
                write_outputs(sink, step.sim_time_ns, rest)
            if sink is not writer:
                sink.finish(summary)
        final = writer.finish(summary) if writer is not None else None
        return EpisodeResult(index=index, seed=seed, summary=summary, path=final)
    finally:
        for sink in sinks:
            sink.close()


# -- parallel workers: one environment per process, built once -------------------------
_WORKER_ENV: PandaTaskEnv | None = None
_WORKER_ARGS: dict[str, Any] = {}
_WORKER_KEY: str | None = None
_WORKER_PERCEPTION: Perception | None = None
_WORKER_CONTROLLERS: dict[str, Controller] = {}


def make_perception(options: dict[str, Any]) -> Perception | None:
    """The Perception `options` ("encoders", "encoder_camera", "checkpoints") describe."""
    if not options.get("encoders"):
        return None
    checkpoints = {k: pathlib.Path(v) for k, v in options.get("checkpoints", {}).items()}
    return Perception(options["encoder_camera"], options["encoders"], checkpoints=checkpoints)


def worker_init(config: dict[str, Any], options: dict[str, Any], *, threads: int | None = 1,
                reuse: bool = False) -> None:
    """Builds this process's environment and models (a pool initializer; with `reuse`,
    keeps what an earlier call built for the same config and options, as on Ray)."""
    global _WORKER_ENV, _WORKER_ARGS, _WORKER_PERCEPTION, _WORKER_KEY
    import json

    import torch

    key = json.dumps([config, options], sort_keys=True)
    if reuse and _WORKER_ENV is not None and key == _WORKER_KEY:
        return
    worker_close()
    if threads is not None:
        torch.set_num_threads(threads)
    _WORKER_ENV = PandaTaskEnv(TaskConfig.from_dict(config))
    _WORKER_ARGS, _WORKER_KEY = options, key
    _WORKER_PERCEPTION = make_perception(options)


def worker_close() -> None:
    """Releases this process's environment and models."""
    global _WORKER_ENV, _WORKER_PERCEPTION
    if _WORKER_ENV is not None:
        _WORKER_ENV.close()
    _WORKER_ENV, _WORKER_PERCEPTION = None, None
    _WORKER_CONTROLLERS.clear()


def worker_episode(index: int, seed: int, path: str | None, policy: str = "expert",
                   extra_sinks: Sequence[SinkFactory] = ()) -> EpisodeResult:
    """Runs one episode in a worker process (controllers are built once per policy)."""
    assert _WORKER_ENV is not None, "worker_init was not called"
    if policy not in _WORKER_CONTROLLERS:
        _WORKER_CONTROLLERS[policy] = make_controller(policy)
    return run_episode(
        _WORKER_ENV,
        seed=seed,
        index=index,
        policy=_WORKER_CONTROLLERS[policy],
        path=pathlib.Path(path) if path else None,
        image_format=_WORKER_ARGS.get("image_format", "jpeg"),
        frame_every=int(_WORKER_ARGS.get("frame_every", 1)),
        perception=_WORKER_PERCEPTION,
        extra_sinks=extra_sinks,
    )
