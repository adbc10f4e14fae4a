"""Joint PD controller (1 kHz) and T-Motor AK80-6 actuator model (10 kHz) as Warp kernels.

Both kernels run over a 2-D launch grid ``(num_envs, motor_count)``. Joint coordinates are
read from Newton's per-env views of ``State.joint_q`` / ``State.joint_qd`` (shapes
``(num_envs, coord_count)`` and ``(num_envs, dof_count)``); the motors are the
``motor_count`` consecutive entries starting at ``q_offset`` / ``qd_offset`` (after the
floating base).

Actuator model
--------------
A linear DC motor behind a 6:1 gear, expressed at the output shaft. Every 100 us substep
the drive's current loop sets the winding voltage from the commanded current,

    v = clamp(R i_cmd + e + K_c (i_cmd - i), -V_supply, V_supply),      e = k_e(w) w,

where ``i_cmd = clamp(tau_demand / k_t(w), -I_max, I_max)`` and ``K_c`` is the proportional
current-loop gain, and the winding current follows the exact solution of
``L di/dt = v - R i - e`` over the substep,

    i <- i_ss + (i - i_ss) * exp(-R dt / L),            i_ss = (v - e) / R.

The output torque is ``k_t(w) * i``. The torque (and back-EMF) constant is reduced linearly
from its nominal value at the rated speed ``w_rated`` = 38.2 rad/s to zero at
``w_zero`` = 44.5 rad/s, which reproduces the AK80-6 torque/speed curve: a flat peak of
``k_t * I_max`` ~= 12 Nm up to the rated speed, then a linear fall to zero, and a peak
mechanical power of about 12 Nm x 38.2 rad/s = 458 W. The effective torque handed to the
physics step is the mean of the 10 substep torques. The winding current is the actuator's
state and persists across physics steps.
"""

import warp as wp


@wp.func
def torque_constant_scale(speed: float, rated_speed: float, zero_torque_speed: float) -> float:
    """Return the factor in [0, 1] that scales the torque constant at joint speed ``speed`` [rad/s]."""
    w = wp.abs(speed)
    if w <= rated_speed:
        return 1.0
    if w >= zero_torque_speed:
        return 0.0
    return (zero_torque_speed - w) / (zero_torque_speed - rated_speed)


@wp.kernel
def pd_torque_kernel(
    joint_q: wp.array2d[float],
    joint_qd: wp.array2d[float],
    q_offset: int,
    qd_offset: int,
    target_q: wp.array2d[float],
    kp: wp.array[float],
    kd: wp.array[float],
    tau_demand: wp.array2d[float],
):
    """Desired motor torque ``Kp (q* - q) - Kd qd`` [N m] per env and motor.

    Args:
        joint_q: Joint coordinates per env, shape ``(num_envs, coord_count)`` [rad].
        joint_qd: Joint velocities per env, shape ``(num_envs, dof_count)`` [rad/s].
        q_offset: Index of the first motor coordinate in ``joint_q``.
        qd_offset: Index of the first motor velocity in ``joint_qd``.
        target_q: PD position targets, shape ``(num_envs, motor_count)`` [rad].
        kp: Proportional gain per motor, shape ``(motor_count,)`` [N m / rad].
        kd: Derivative gain per motor, shape ``(motor_count,)`` [N m s / rad].
        tau_demand: Output, desired torque, shape ``(num_envs, motor_count)`` [N m].
    """
    env, m = wp.tid()
    q = joint_q[env, q_offset + m]
    qd = joint_qd[env, qd_offset + m]
    tau_demand[env, m] = kp[m] * (target_q[env, m] - q) - kd[m] * qd


@wp.kernel
def ak80_6_actuator_kernel(
    tau_demand: wp.array2d[float],
    joint_qd: wp.array2d[float],
    qd_offset: int,
    substep_count: int,
    substep_dt: float,
    supply_voltage: float,
    resistance: float,
    inductance: float,
    torque_constant: float,
    current_limit: float,
    current_loop_gain: float,
    rated_speed: float,
    zero_torque_speed: float,
    current: wp.array2d[float],
    joint_f: wp.array2d[float],
    out_torque: wp.array2d[float],
    out_speed: wp.array2d[float],
    out_electrical_power: wp.array2d[float],
    out_mechanical_power: wp.array2d[float],
):
    """Advance the AK80-6 model by ``substep_count`` substeps and write the effective torque.

    All quantities are at the output shaft (after the gear): ``torque_constant`` [N m / A] is
    the motor constant times the gear ratio, and it doubles as the back-EMF constant
    [V s / rad].

    Args:
        tau_demand: Desired torque from the PD controller, ``(num_envs, motor_count)`` [N m].
        joint_qd: Joint velocities per env, ``(num_envs, dof_count)`` [rad/s].
        qd_offset: Index of the first motor velocity in ``joint_qd`` and ``joint_f``.
        substep_count: Internal substeps per physics step (10 for 10 kHz in a 1 ms step).
        substep_dt: Internal substep [s].
        supply_voltage: Supply voltage [V].
        resistance: Winding resistance [ohm].
        inductance: Winding inductance [H].
        torque_constant: Nominal output torque constant [N m / A].
        current_limit: Drive current limit [A].
        current_loop_gain: Proportional gain of the drive's current loop [V / A].
        rated_speed: Speed where the torque constant starts to fall [rad/s].
        zero_torque_speed: Speed where the torque constant reaches zero [rad/s].
        current: Winding current per motor, read and updated, ``(num_envs, motor_count)`` [A].
        joint_f: Output, generalized joint forces per env, ``(num_envs, dof_count)`` [N m].
        out_torque: Output, effective torque of this step [N m].
        out_speed: Output, joint speed of this step [rad/s].
        out_electrical_power: Output, mean electrical input power of this step [W].
        out_mechanical_power: Output, mean mechanical output power of this step [W].
    """
    env, m = wp.tid()
    speed = joint_qd[env, qd_offset + m]
    kt = torque_constant * torque_constant_scale(speed, rated_speed, zero_torque_speed)
    back_emf = kt * speed
    i_cmd = 0.0
    if kt > 0.0:
        i_cmd = wp.clamp(tau_demand[env, m] / kt, -current_limit, current_limit)
    decay = wp.exp(-resistance * substep_dt / inductance)

    i = current[env, m]
    torque_sum = float(0.0)  # noqa: UP018  (a dynamic Warp variable)
    electrical_sum = float(0.0)  # noqa: UP018
    for _s in range(substep_count):
        voltage = resistance * i_cmd + back_emf + current_loop_gain * (i_cmd - i)
        voltage = wp.clamp(voltage, -supply_voltage, supply_voltage)
        i_ss = (voltage - back_emf) / resistance
        i = i_ss + (i - i_ss) * decay
        torque_sum += kt * i
        electrical_sum += voltage * i
    current[env, m] = i

    inv_count = 1.0 / float(substep_count)
    torque = torque_sum * inv_count
    joint_f[env, qd_offset + m] = torque
    out_torque[env, m] = torque
    out_speed[env, m] = speed
    out_electrical_power[env, m] = electrical_sum * inv_count
    out_mechanical_power[env, m] = torque * speed
