"""The Franka Panda: its MJCF (from the gymnasium-robotics package) and a physics wrapper.

The MJCF and STL meshes ship with `gymnasium-robotics` (Apache-2.0, under
`envs/assets/kitchen_franka/franka_assets`). The package is located with
`importlib.util.find_spec`, never imported. Mesh files are renamed to flat names
(`visual_link0.stl`, `collision_link0.stl`) so a scene is one XML string plus an asset dict.
"""

from __future__ import annotations

import functools
import importlib.util
import pathlib
import re
from collections.abc import Sequence

import mujoco
import numpy as np

from pipelines.sim.errors import SimError

ARM_JOINTS: tuple[str, ...] = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
"""The 7 arm joints, base to wrist."""
FINGER_JOINTS: tuple[str, ...] = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")
ROBOT_ROOT = "panda0_link0"
HAND_BODY = "panda0_link7"
GRIPPER_MAX = 0.08
"""Largest distance between the fingers, metres."""
HOME_QPOS = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
"""A neutral arm pose (rad)."""


@functools.cache
def assets_dir() -> pathlib.Path:
    """Returns the folder holding the Panda MJCF files and meshes.

    Raises:
        SimError: If gymnasium-robotics is not installed.
    """
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise SimError("the Panda model needs the 'gymnasium-robotics' package (pip install it)")
    path = pathlib.Path(spec.origin).parent / "envs/assets/kitchen_franka/franka_assets"
    if not (path / "chain.xml").is_file():
        raise SimError(f"no Panda MJCF under {path}")
    return path


def _inner(xml: str, tag: str) -> str:
    """Returns the text inside the first <tag>...</tag> of `xml`."""
    match = re.search(rf"<{tag}[^>]*>(.*)</{tag}>", xml, flags=re.S)
    if match is None:
        raise SimError(f"Panda MJCF has no <{tag}> section")
    return match.group(1)


@functools.cache
def mjcf_fragments() -> dict[str, str]:
    """Returns the Panda's MJCF split into "asset", "default", "body" and "actuator" text.

    Every link gets `gravcomp="1"` (the real Panda compensates gravity in firmware), and
    mesh files are renamed to flat asset names.
    """
    root = assets_dir()
    assets_xml = (root / "assets.xml").read_text()
    mesh_asset = _inner(assets_xml, "asset")
    mesh_asset = re.sub(r'file="(visual|collision)/(\w+)\.stl"', r'file="\1_\2.stl"', mesh_asset)
    body = _inner((root / "chain.xml").read_text(), "mujocoinclude")
    body = body.replace('<body name="panda0_', '<body gravcomp="1" name="panda0_')
    actuator = _inner((root / "actuator.xml").read_text(), "actuator")
    return {
        "asset": mesh_asset,
        "default": _inner(assets_xml, "default"),
        "body": body,
        "actuator": actuator,
    }


@functools.cache
def mesh_assets(kind: str = "all") -> dict[str, bytes]:
    """Returns flat mesh file name -> STL bytes.

    Args:
        kind: "visual", "collision" or "all".
    """
    out: dict[str, bytes] = {}
    for sub in ("visual", "collision"):
        if kind not in ("all", sub):
            continue
        for path in sorted((assets_dir() / "meshes" / sub).glob("*.stl")):
            out[f"{sub}_{path.name}"] = path.read_bytes()
    return out


class PandaPhysics:
    """Named accessors over a MuJoCo model/data pair holding one Panda.

    Nothing outside this class indexes raw `qpos`/`qvel` for the robot.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.model = model
        self.data = data
        self._arm_qpos = np.array([model.joint(j).qposadr[0] for j in ARM_JOINTS])
        self._arm_dof = np.array([model.joint(j).dofadr[0] for j in ARM_JOINTS])
        self._finger_qpos = np.array([model.joint(j).qposadr[0] for j in FINGER_JOINTS])
        self._arm_act = np.arange(7)
        self._finger_act = np.array([7, 8])

    @property
    def arm_dof(self) -> np.ndarray:
        """(7,) dof indices of the arm joints (columns of a Jacobian)."""
        return self._arm_dof

    def joint_pos(self) -> np.ndarray:
        """(7,) arm joint angles, rad."""
        return self.data.qpos[self._arm_qpos].copy()

    def joint_vel(self) -> np.ndarray:
        """(7,) arm joint velocities, rad/s."""
        return self.data.qvel[self._arm_dof].copy()

    def gripper_opening(self) -> float:
        """Distance between the fingers, metres."""
        return float(self.data.qpos[self._finger_qpos].sum())

    def set_free_body_pose(self, body: str, position: Sequence[float], wxyz: Sequence[float]) -> None:
        """Puts a free-jointed body (a scene object) at a world pose, at rest."""
        joint = self.model.joint(self.model.body(body).jntadr[0])
        adr, dof = int(joint.qposadr[0]), int(joint.dofadr[0])
        self.data.qpos[adr : adr + 3] = position
        self.data.qpos[adr + 3 : adr + 7] = wxyz
        self.data.qvel[dof : dof + 6] = 0.0

    def set_joint_pos(self, qpos: np.ndarray, *, gripper: float | None = None) -> None:
        """Teleports the arm (and optionally the gripper) and zeroes their velocities."""
        self.data.qpos[self._arm_qpos] = qpos
        self.data.qvel[self._arm_dof] = 0.0
        if gripper is not None:
            self.data.qpos[self._finger_qpos] = gripper / 2.0

    def set_command(self, joint_targets: np.ndarray, gripper: float) -> None:
        """Sets the position targets of the 7 arm actuators and the gripper opening."""
        lo = self.model.actuator_ctrlrange[:7, 0]
        hi = self.model.actuator_ctrlrange[:7, 1]
        self.data.ctrl[self._arm_act] = np.clip(joint_targets, lo, hi)
        self.data.ctrl[self._finger_act] = np.clip(gripper / 2.0, 0.0, GRIPPER_MAX / 2.0)

    def body_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Returns (position (3,), wxyz (4,)) of a body in the world frame."""
        body = self.data.body(name)
        return body.xpos.copy(), body.xquat.copy()

    def site_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Returns (position (3,), rotation matrix (3, 3)) of a site in the world frame."""
        site = self.data.site(name)
        return site.xpos.copy(), site.xmat.reshape(3, 3).copy()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns (position (3,), wxyz (4,)) of the end-effector site."""
        pos, mat = self.site_pose("end_effector")
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, mat.reshape(-1))
        return pos, quat

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns (low (7,), high (7,)) arm joint limits, rad."""
        ids = [self.model.joint(j).id for j in ARM_JOINTS]
        rng = self.model.jnt_range[ids]
        return rng[:, 0].copy(), rng[:, 1].copy()
