"""Damped least-squares inverse kinematics on a scratch copy of the simulation.

Used by the scripted experts to turn Cartesian waypoints of a site (the held cup, the
fingertips) into 7 joint targets. It never touches the live `MjData`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from pipelines.sim.panda import PandaPhysics


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle (3,) rotating `current` (3, 3) onto `target` (3, 3), world frame."""
    q_target = np.empty(4)
    q_current = np.empty(4)
    mujoco.mju_mat2Quat(q_target, target.reshape(-1))
    mujoco.mju_mat2Quat(q_current, current.reshape(-1))
    err = np.empty(3)
    mujoco.mju_subQuat(err, q_target, q_current)  # in the current (local) frame
    return current @ err


class SiteIK:
    """Solves for arm joints that put a site at a position (and optionally a rotation).

    Args:
        model: The scene model.
        site: Name of the site to place.
        rotation_weight: Weight of the orientation error against the position error (m).
        damping: Levenberg-Marquardt damping.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site: str,
        *,
        rotation_weight: float = 0.3,
        damping: float = 1e-3,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.physics = PandaPhysics(model, self.data)
        self.site_id = model.site(site).id
        self.rotation_weight = rotation_weight
        self.damping = damping
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._low, self._high = self.physics.joint_limits()

    def site_pose(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: (position (3,), rotation (3, 3)) of the site at `qpos` (7,)."""
        self.physics.set_joint_pos(qpos)
        mujoco.mj_kinematics(self.model, self.data)
        return self.physics.site_pose(self.model.site(self.site_id).name)

    def solve(
        self,
        q_init: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray | None = None,
        *,
        iterations: int = 60,
        tolerance: float = 1e-4,
        posture: np.ndarray | None = None,
        posture_weight: float = 0.0,
    ) -> tuple[np.ndarray, float]:
        """Returns (joint angles (7,), final weighted error) starting from `q_init` (7,).

        Args:
            q_init: Starting joint angles (warm start).
            position: Target site position (3,), world frame.
            rotation: Target site rotation (3, 3), or None to ignore orientation.
            iterations: Maximum Gauss-Newton iterations.
            tolerance: Stop when the weighted error norm falls below this.
            posture: Joint angles (7,) to prefer in the null space, or None.
            posture_weight: Gain of the null-space pull toward `posture`.
        """
        q = np.array(q_init, dtype=float)
        dof = self.physics.arm_dof
        err_norm = np.inf
        for _ in range(iterations):
            pos, mat = self.site_pose(q)
            err_p = position - pos
            if rotation is None:
                err = err_p
            else:
                err = np.concatenate([err_p, self.rotation_weight * rotation_error(rotation, mat)])
            err_norm = float(np.linalg.norm(err))
            if err_norm < tolerance:
                break
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site_id)
            jac = self._jacp[:, dof]
            if rotation is not None:
                jac = np.vstack([jac, self.rotation_weight * self._jacr[:, dof]])
            jjt = jac @ jac.T + self.damping * np.eye(jac.shape[0])
            dq = jac.T @ np.linalg.solve(jjt, err)
            if posture is not None and posture_weight > 0:
                null = np.eye(7) - np.linalg.pinv(jac) @ jac
                dq += posture_weight * null @ (posture - q)
            step = np.linalg.norm(dq)
            if step > 0.3:
                dq *= 0.3 / step
            q = np.clip(q + dq, self._low, self._high)
        return q, err_norm


def cartesian_path(
    ik: SiteIK,
    q: np.ndarray,
    tip: np.ndarray,
    path: list[tuple[np.ndarray, float]],
    hz: float,
    rotation: np.ndarray,
) -> np.ndarray:
    """Joint targets, one per control step, moving the site along straight segments.

    Args:
        ik: The solver of the site.
        q: (7,) joints at the start (warm start).
        tip: (3,) site position at the start.
        path: (waypoint (3,), seconds) segments, each min-jerk timed.
        hz: Control rate.
        rotation: (3, 3) site rotation held throughout.

    Returns:
        (T, 7) joint targets within the joint limits.
    """
    from pipelines.sim.task import min_jerk

    out = []
    for waypoint, seconds in path:
        for w in min_jerk(max(int(round(seconds * hz)), 1)):
            q, _ = ik.solve(q, tip + w * (waypoint - tip), rotation, iterations=30)
            out.append(q)
        tip = waypoint
    low, high = ik.physics.joint_limits()
    return np.clip(np.array(out).reshape(-1, 7), low, high)
