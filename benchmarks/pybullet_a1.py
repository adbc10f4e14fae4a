"""One A1 in PyBullet, the paper's simulator, driven by joint torques: the reference of the benchmarks.

The robot is ``a1.urdf`` from the ``pybullet`` package, in the standing pose, with PyBullet's
velocity motors switched off so that only the torques given to :meth:`PyBulletA1.step` act.
"""

from __future__ import annotations

import math

import numpy as np

from agile_newton import robot


class PyBulletA1:
    """An A1 in its own PyBullet ``DIRECT`` client (close it, or use it as a context manager).

    Args:
        base_position: Initial trunk position [m].
        yaw: Initial heading [rad].
        flags: ``loadURDF`` flags; 0 is PyBullet's default, which recomputes the link inertias
            from the collision shapes (``pybullet.URDF_USE_INERTIA_FROM_FILE`` keeps the URDF's).
        plane: Put the robot on PyBullet's ``plane.urdf`` (lateral friction 1.0).
        physics_dt: Step of :meth:`step` [s].
    """

    def __init__(
        self,
        *,
        base_position: tuple[float, float, float] = (0.0, 0.0, 0.30),
        yaw: float = 0.0,
        flags: int = 0,
        plane: bool = True,
        physics_dt: float = 1e-3,
    ):
        import pybullet as p
        import pybullet_data

        self._p = p
        self.client = p.connect(p.DIRECT)
        try:
            p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
            p.setGravity(0, 0, -9.81, physicsClientId=self.client)
            p.setTimeStep(physics_dt, physicsClientId=self.client)
            if plane:
                p.loadURDF("plane.urdf", physicsClientId=self.client)
            orientation = (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
            self.body = p.loadURDF(
                robot.urdf_path(), list(base_position), orientation, flags=flags, physicsClientId=self.client
            )
            by_name = {
                p.getJointInfo(self.body, j, physicsClientId=self.client)[1].decode(): j
                for j in range(p.getNumJoints(self.body, physicsClientId=self.client))
            }
            self.joints = [by_name[n] for n in robot.JOINT_NAMES]
            """PyBullet joint indices of the 12 motors, in motor order."""
            for j, q in zip(self.joints, robot.STANDING_POSE, strict=True):
                p.resetJointState(self.body, j, q, physicsClientId=self.client)
            p.setJointMotorControlArray(
                self.body, self.joints, p.VELOCITY_CONTROL, forces=[0.0] * 12, physicsClientId=self.client
            )
        except BaseException:
            p.disconnect(self.client)
            raise

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Motor angles [rad] and speeds [rad/s], ``(12,)`` each."""
        states = self._p.getJointStates(self.body, self.joints, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def step(self, torque: np.ndarray) -> None:
        """Apply the motor torques [N m] for one physics step."""
        p = self._p
        p.setJointMotorControlArray(
            self.body,
            self.joints,
            p.TORQUE_CONTROL,
            forces=np.asarray(torque).tolist(),
            physicsClientId=self.client,
        )
        p.stepSimulation(physicsClientId=self.client)

    def base_position(self) -> np.ndarray:
        """Trunk position [m]."""
        return np.array(self._p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)[0])

    def close(self) -> None:
        """Disconnect the client."""
        self._p.disconnect(self.client)

    def __enter__(self) -> PyBulletA1:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
