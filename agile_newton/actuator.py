"""Typed configuration of the joint PD controller and the AK80-6 actuators, and their launcher.

The physics lives in :mod:`kernels.actuator`; this module holds the parameters, validates
them, owns the per-motor buffers and launches the two kernels. :func:`ak80_6_step` is the same
actuator model in numpy, the host reference that the kernel is tested against and that drives
the PyBullet A1 of ``benchmarks.fidelity``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from kernels.actuator import ak80_6_actuator_kernel, pd_torque_kernel

from .robot import MOTOR_COUNT


@dataclasses.dataclass(frozen=True, kw_only=True)
class PDGains:
    """Joint PD gains, one value per motor type.

    The defaults are the public A1 gains of Google's motion_imitation code: Kp 100 N m/rad on
    every joint, Kd 1 N m s/rad on abduction and 2 N m s/rad on hip and knee.
    """

    kp_abduction: float = 100.0
    """Proportional gain of the abduction (hip roll) joints [N m / rad]."""
    kp_hip: float = 100.0
    """Proportional gain of the hip (thigh pitch) joints [N m / rad]."""
    kp_knee: float = 100.0
    """Proportional gain of the knee joints [N m / rad]."""
    kd_abduction: float = 1.0
    """Derivative gain of the abduction joints [N m s / rad]."""
    kd_hip: float = 2.0
    """Derivative gain of the hip joints [N m s / rad]."""
    kd_knee: float = 2.0
    """Derivative gain of the knee joints [N m s / rad]."""

    def per_motor(self) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(kp, kd)`` as arrays of shape ``(12,)`` in motor order."""
        kp = np.array([self.kp_abduction, self.kp_hip, self.kp_knee] * 4, dtype=np.float32)
        kd = np.array([self.kd_abduction, self.kd_hip, self.kd_knee] * 4, dtype=np.float32)
        return kp, kd


@dataclasses.dataclass(frozen=True, kw_only=True)
class AK80_6Config:
    """T-Motor AK80-6 as a linear DC motor, at the output shaft unless stated otherwise.

    Datasheet values: 24 V supply, 0.17 ohm phase-phase resistance, 57 uH inductance,
    motor-side torque constant 0.091 N m/A, 6:1 gear. The current limit is set so that the
    peak output torque is the 12 Nm that the paper quotes (0.546 N m/A x 22 A = 12.0 N m).
    """

    supply_voltage: float = 24.0
    """Supply voltage [V]."""
    resistance: float = 0.17
    """Winding resistance (phase to phase) [ohm]."""
    inductance: float = 57e-6
    """Winding inductance [H]."""
    motor_torque_constant: float = 0.091
    """Torque constant at the rotor [N m / A]; also the back-EMF constant [V s / rad]."""
    gear_ratio: float = 6.0
    """Gear reduction (rotor turns per output turn)."""
    current_limit: float = 22.0
    """Drive current limit [A]."""
    current_loop_gain: float = 0.25
    """Proportional gain of the drive's current loop [V / A]."""
    rated_speed: float = 38.2
    """Output speed where the torque constant starts to fall [rad/s]."""
    zero_torque_speed: float = 44.5
    """Output speed where the torque constant reaches zero [rad/s]."""
    substep_count: int = 10
    """Internal substeps per physics step (10 substeps of 100 us in a 1 ms step)."""

    @property
    def torque_constant(self) -> float:
        """Output-side torque constant [N m / A]."""
        return self.motor_torque_constant * self.gear_ratio

    @property
    def peak_torque(self) -> float:
        """Peak output torque [N m]."""
        return self.torque_constant * self.current_limit

    @property
    def peak_mechanical_power(self) -> float:
        """Upper bound of the mechanical output power, peak torque at rated speed [W]."""
        return self.peak_torque * self.rated_speed

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first parameter that is not physically meaningful."""
        for name in ("supply_voltage", "resistance", "inductance", "motor_torque_constant", "gear_ratio"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"AK80_6Config.{name} must be positive, got {getattr(self, name)}")
        if not self.current_limit > 0.0 or self.current_loop_gain < 0.0:
            raise ValueError("AK80_6Config.current_limit must be positive and current_loop_gain non-negative")
        if not 0.0 < self.rated_speed < self.zero_torque_speed:
            raise ValueError(
                f"AK80_6Config needs 0 < rated_speed < zero_torque_speed, got {self.rated_speed}, "
                f"{self.zero_torque_speed}"
            )
        if self.substep_count < 1:
            raise ValueError(f"AK80_6Config.substep_count must be >= 1, got {self.substep_count}")


def ak80_6_step(
    tau_demand: np.ndarray,
    speed: np.ndarray,
    current: np.ndarray,
    config: AK80_6Config = AK80_6Config(),
    physics_dt: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One physics step of the AK80-6 model in numpy (float64): the host reference of the kernel.

    :func:`kernels.actuator.ak80_6_actuator_kernel` computes the same equations (see that module).

    Args:
        tau_demand: Torque demanded by the PD controller [N m], any shape.
        speed: Joint speed, held over the step [rad/s], same shape.
        current: Winding current at the start of the step [A], same shape; not modified.
        config: Actuator parameters.
        physics_dt: Physics step [s], split into ``config.substep_count`` substeps.

    Returns:
        ``(torque, current, electrical_power, mechanical_power)``: the effective torque of the
        step (mean of the substep torques) [N m], the winding current at its end (the state to
        pass to the next step) [A], and the mean electrical input and mechanical output power [W].
    """
    tau_demand = np.asarray(tau_demand, np.float64)
    speed = np.asarray(speed, np.float64)
    i = np.array(current, np.float64)
    w = np.abs(speed)
    scale = np.clip(
        (config.zero_torque_speed - w) / (config.zero_torque_speed - config.rated_speed), 0.0, 1.0
    )
    kt = config.torque_constant * scale
    back_emf = kt * speed
    with np.errstate(divide="ignore", invalid="ignore"):
        i_cmd = np.where(kt > 0.0, np.clip(tau_demand / kt, -config.current_limit, config.current_limit), 0.0)
    decay = np.exp(-config.resistance * (physics_dt / config.substep_count) / config.inductance)
    torque = np.zeros_like(i)
    electrical = np.zeros_like(i)
    for _ in range(config.substep_count):
        voltage = np.clip(
            config.resistance * i_cmd + back_emf + config.current_loop_gain * (i_cmd - i),
            -config.supply_voltage,
            config.supply_voltage,
        )
        i_ss = (voltage - back_emf) / config.resistance
        i = i_ss + (i - i_ss) * decay
        torque += kt * i
        electrical += voltage * i
    torque /= config.substep_count
    return torque, i, electrical / config.substep_count, torque * speed


class MotorDrive:
    """PD controller plus AK80-6 actuators for ``num_envs`` robots of 12 motors.

    Owns the PD targets, the actuator state (winding currents) and the per-motor records of
    the last physics step, all Warp arrays of shape ``(num_envs, 12)`` on ``device``.

    Args:
        num_envs: Number of robots.
        device: Warp device.
        gains: PD gains; a :class:`PDGains` or a pair of arrays ``(kp, kd)`` of shape ``(12,)``.
        actuator: Actuator parameters.
        physics_dt: Physics step [s]; the actuator substep is ``physics_dt / substep_count``.
    """

    def __init__(
        self,
        num_envs: int,
        *,
        device: wp.context.Devicelike,
        gains: PDGains | tuple[np.ndarray, np.ndarray] = PDGains(),
        actuator: AK80_6Config = AK80_6Config(),
        physics_dt: float = 1e-3,
    ):
        if num_envs <= 0:
            raise ValueError(f"num_envs must be positive, got {num_envs}")
        if not physics_dt > 0.0:
            raise ValueError(f"physics_dt must be positive, got {physics_dt}")
        actuator.validate()
        kp, kd = gains.per_motor() if isinstance(gains, PDGains) else gains
        kp = np.asarray(kp, dtype=np.float32)
        kd = np.asarray(kd, dtype=np.float32)
        if kp.shape != (MOTOR_COUNT,) or kd.shape != (MOTOR_COUNT,):
            raise ValueError(f"gains must have shape ({MOTOR_COUNT},) each, got {kp.shape} and {kd.shape}")

        self.num_envs = num_envs
        self.device = wp.get_device(device)
        self.actuator = actuator
        self.substep_dt = physics_dt / actuator.substep_count
        shape = (num_envs, MOTOR_COUNT)
        self.kp = wp.array(kp, dtype=float, device=self.device)
        self.kd = wp.array(kd, dtype=float, device=self.device)
        self.target_q = wp.zeros(shape, dtype=float, device=self.device)
        """PD position targets [rad]."""
        self.tau_demand = wp.zeros(shape, dtype=float, device=self.device)
        """Torque demanded by the PD controller in the last physics step [N m]."""
        self.current = wp.zeros(shape, dtype=float, device=self.device)
        """Winding current, the actuator state [A]."""
        self.torque = wp.zeros(shape, dtype=float, device=self.device)
        """Effective output torque of the last physics step [N m]."""
        self.speed = wp.zeros(shape, dtype=float, device=self.device)
        """Joint speed of the last physics step [rad/s]."""
        self.electrical_power = wp.zeros(shape, dtype=float, device=self.device)
        """Electrical input power of the last physics step [W]."""
        self.mechanical_power = wp.zeros(shape, dtype=float, device=self.device)
        """Mechanical output power of the last physics step [W]."""

    def compute_pd(self, joint_q: wp.array2d, joint_qd: wp.array2d, *, q_offset: int, qd_offset: int) -> None:
        """Fill :attr:`tau_demand` from the joint state (the 1 kHz PD)."""
        wp.launch(
            pd_torque_kernel,
            dim=(self.num_envs, MOTOR_COUNT),
            inputs=[joint_q, joint_qd, q_offset, qd_offset, self.target_q, self.kp, self.kd],
            outputs=[self.tau_demand],
            device=self.device,
        )

    def apply_actuators(self, joint_qd: wp.array2d, joint_f: wp.array2d, *, qd_offset: int) -> None:
        """Run the actuator substeps on :attr:`tau_demand` and write the torque into ``joint_f``."""
        a = self.actuator
        wp.launch(
            ak80_6_actuator_kernel,
            dim=(self.num_envs, MOTOR_COUNT),
            inputs=[
                self.tau_demand,
                joint_qd,
                qd_offset,
                a.substep_count,
                self.substep_dt,
                a.supply_voltage,
                a.resistance,
                a.inductance,
                a.torque_constant,
                a.current_limit,
                a.current_loop_gain,
                a.rated_speed,
                a.zero_torque_speed,
                self.current,
            ],
            outputs=[
                joint_f,
                self.torque,
                self.speed,
                self.electrical_power,
                self.mechanical_power,
            ],
            device=self.device,
        )
