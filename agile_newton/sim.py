"""Batched A1 simulation: ``num_envs`` worlds in one Newton model, stepped by SolverMuJoCo.

One policy step is ``action_repeat`` physics steps of ``physics_dt``; each physics step runs
the PD kernel, the actuator kernel (its internal substeps included) and one Newton step. The
whole policy step is a fixed sequence of kernel launches with no host round trip, so it is
captured once into a graph and replayed: a CUDA graph on a GPU, Warp's CPU graph on the CPU
(:attr:`SimConfig.graph`).

MuJoCo Warp works in buffers of fixed size: ``njmax`` constraint rows per world and
``nconmax`` contacts per world (one contact buffer of ``nconmax x num_envs`` shared by all
worlds). A step that needs more leaves the rest out, and that world moves with part of its
contacts missing. Every physics step reports such overflows per world; :attr:`A1Sim.overflow`
holds, per world, whether one happened in the last policy step.

The last physics step of every policy step also hands the solver's contact forces to a contact
sensor on the toe spheres (:class:`newton.sensors.SensorContact`): :attr:`A1Sim.foot_force` is
the force the ground exerts on each foot at the end of the policy step, what the A1's foot force
sensors measure.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import newton
import numpy as np
import warp as wp
from mujoco_warp import DisableBit, OverflowType
from newton.sensors import SensorContact

from .actuator import AK80_6Config, MotorDrive, PDGains
from .contact import ContactMaterial, set_shape_material
from .course import CourseSpec, add_course
from .robot import BASE_COORD_COUNT, BASE_DOF_COUNT, InertiaSource, add_a1, toe_spheres

_ADDED = {"added": True}
"""Field metadata of the MuJoCo options: a saved config without them was simulated as their
defaults simulate it (MuJoCo's options, and for the A1 the same motion up to float rounding with
Euler and no passive forces, ``tests/test_sim.py``), so it loads at the defaults."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Simulation settings shared by every env."""

    physics_dt: float = 1e-3
    """Rigid-body, contact and PD step [s] (1 kHz)."""
    action_repeat: int = 10
    """Physics steps per policy step (10 gives a 100 Hz policy)."""
    use_mujoco_contacts: bool = False
    """Use MuJoCo Warp's own collision detection instead of Newton's CollisionPipeline.

    Newton's pipeline is the default: on the 2-core CPU it measured faster at 4 and at 1024
    envs (``python -m benchmarks.throughput --contacts both``) and keeps the robot standing.
    """
    base_height: float = 0.30
    """Initial trunk height above the course surface [m]."""
    contact_gap: float = 0.01
    """Contact detection gap of every shape [m] (Newton's ``ModelBuilder.rigid_gap``).

    Newton's pipeline generates a contact for two shapes closer than the sum of their gaps, so a
    contact exists before the shapes touch as long as they close at under 2 x 0.01 m per 1 ms
    step (20 m/s). Newton's default, 0.1 m, made every limb within 20 cm of the ground a contact
    to detect and hand to MuJoCo. An open-loop trot at 512 envs on the 2-core CPU ran the same
    trajectory, to the bit, with 0.1 / 0.02 / 0.005 m, at 63.7 / 54.5 / 52.5 us per env-step.

    Every robot shape collides with the course (the robot never with itself): a nose-down trunk
    puts the hip motors, which sit ahead of the trunk box, on the ground first. With the 1 cm gap
    the hips' pairs cost nothing measurable; with 0.1 m, leaving them out halved the collision
    time."""
    njmax: int = 256
    """Constraint rows per world reserved in MuJoCo Warp (4 per frictional contact with the
    pyramidal cone, plus joint limits). A world that needs more loses the rest; it is flagged in
    :attr:`A1Sim.overflow` and its episode ends (:class:`~agile_newton.env.MentorEnv`). Crashes
    at the gap need the most: ``python -m benchmarks.constraint_rows`` (512 envs at a 0.7 m gap,
    random constant actions and nose-down dives into the far wall, ``results/constraint_rows``)
    measured at most 116 rows in a world (88 in episodes that end at the task's falls), and a
    run of such crashes with 128 reserved reached 156 in two of 512 worlds: 256 is 2.2x the
    116 and 1.6x the 156. The capacity sets the size of MuJoCo Warp's per-world solver arrays
    and so its cost: with 256 rows the full physics step of 1024 envs on the CPU ran at 0.96x
    the rate of 128 standing, 0.95x with stumbling robots (``python -m benchmarks.throughput``).
    Not physics: :meth:`physics`."""
    nconmax: int = 128
    """Contacts per world reserved in MuJoCo Warp. The worlds share one buffer of
    ``nconmax x num_envs`` contacts, so a world may hold more than ``nconmax`` while others hold
    fewer; when the whole buffer is full, every world is flagged (:attr:`A1Sim.overflow`). A
    capacity, not physics: :meth:`physics`."""
    integrator: Literal["euler", "implicitfast"] = dataclasses.field(default="euler", metadata=_ADDED)
    """MuJoCo's integrator. ``implicitfast`` (Newton's default) integrates the velocity
    derivatives of damping and actuator forces implicitly. The A1 has no joint damping and its
    motor torques come through ``joint_f``, so there are none: ``euler`` steps the same motion
    (to the bit alone, up to float rounding with ``passive_forces`` off too: ``tests/test_sim.py``)
    without computing them; 1.05x the physics rate at 1024 envs on the CPU (``python -m
    benchmarks.physics_options``, ``docs/benchmarks.md``)."""
    passive_forces: bool = dataclasses.field(default=False, metadata=_ADDED)
    """Compute MuJoCo's passive forces (joint springs and dampers, gravity compensation). The A1
    has none (no stiffness, damping or gravity compensation: :class:`A1Sim` refuses ``False``
    for a model with any), so they are off by default: the same motion without their kernels
    and, with ``euler``, without its implicit damping step, a second factorisation of the mass
    matrix (1.07-1.10x the physics rate)."""
    graph: bool = dataclasses.field(default=True, metadata=_ADDED)
    """Capture the policy step's launches into a graph on the first :meth:`A1Sim.step` and
    replay it after: a CUDA graph on a GPU, Warp's CPU graph on the CPU. The same kernels on
    the same arrays, to the bit, without Python's launch overhead (1.22-1.24x the CPU physics
    rate at 1024 envs). ``False`` launches every kernel from Python, for tools that hook into a
    physics step (``benchmarks.physics_profile``, ``benchmarks.constraint_rows``)."""
    solver: Literal["newton", "cg"] = dataclasses.field(default="newton", metadata=_ADDED)
    """MuJoCo's constraint solver: Newton's method (MuJoCo's default) or conjugate gradients."""
    iterations: int = dataclasses.field(default=100, metadata=_ADDED)
    """Most solver iterations per physics step (MuJoCo's default); a world stops at
    ``tolerance``, and a batch stops when its last world does."""
    ls_iterations: int = dataclasses.field(default=50, metadata=_ADDED)
    """Most line-search iterations per solver iteration (MuJoCo's default)."""
    tolerance: float = dataclasses.field(default=1e-8, metadata=_ADDED)
    """Solver tolerance on the relative improvement of the cost (MuJoCo's default)."""
    cone: Literal["pyramidal", "elliptic"] = dataclasses.field(default="pyramidal", metadata=_ADDED)
    """Friction cone: pyramidal (MuJoCo's default; 4 rows per contact) or elliptic (3 rows)."""
    jacobian: Literal["dense", "sparse"] = dataclasses.field(default="dense", metadata=_ADDED)
    """Layout of MuJoCo Warp's constraint Jacobian and mass matrix; MuJoCo picks dense for the
    A1's 18 DOFs. Sparse ran at 0.81x standing and 0.83x stumbling on the CPU."""
    pd: PDGains = PDGains()
    """Joint PD gains."""
    actuator: AK80_6Config = AK80_6Config()
    """Actuator model parameters."""
    robot_contact: ContactMaterial = ContactMaterial()
    """Friction of every robot shape. MuJoCo gives a contact the larger of its two shapes'
    friction (PyBullet multiplies them); with ``course_contact`` at the same 0.5, a foot on the
    ground sees 0.5, as the A1 (0.5) on PyBullet's plane (1.0) does."""
    course_contact: ContactMaterial = ContactMaterial()
    """Friction of every course shape (ground boxes, hurdle)."""
    robot_inertia: InertiaSource = "pybullet"
    """Link inertias of the A1 (:data:`~agile_newton.robot.InertiaSource`): ``"pybullet"`` as
    PyBullet recomputes them by default (trunk pitch 0.034 instead of 0.057 kg m^2), which is how
    the paper's code loads the A1, or ``"urdf"`` as written in ``a1.urdf``. Masses and centres of
    mass are the URDF's either way. Against PyBullet with the AK80-6 model on both sides
    (``python -m benchmarks.fidelity``), the median difference in 2 s distance over its trot grid
    is 16.9 % with PyBullet's inertias and 26.2 % with the URDF's; the standing height is 2.5 mm
    from PyBullet's with either."""

    def solver_options(self) -> dict:
        """The keyword options of ``newton.solvers.SolverMuJoCo`` that these settings set."""
        return {
            "integrator": self.integrator,
            "solver": self.solver,
            "iterations": self.iterations,
            "ls_iterations": self.ls_iterations,
            "tolerance": self.tolerance,
            "cone": self.cone,
            "jacobian": self.jacobian,
        }

    def physics(self) -> SimConfig:
        """These settings with the fields of :data:`EXECUTION_FIELDS` at their defaults.

        ``njmax`` and ``nconmax`` size MuJoCo Warp's buffers; while no world overflows them
        (:attr:`A1Sim.overflow`), a world's rows and contacts are the same with any capacity
        and so is its motion (the same trajectory to the bit, ``tests/test_sim.py``); ``graph``
        replays the same launches. A result trained with other such settings was trained on the
        same physics: compare with :meth:`same_physics`, and build its envs with the current ones.
        """
        defaults = SimConfig()
        return dataclasses.replace(self, **{name: getattr(defaults, name) for name in EXECUTION_FIELDS})

    def same_physics(self, other: SimConfig) -> bool:
        """Whether ``other`` simulates the same physics: equal but for :data:`EXECUTION_FIELDS`."""
        return self.physics() == other.physics()


EXECUTION_FIELDS: tuple[str, ...] = ("njmax", "nconmax", "graph")
"""The :class:`SimConfig` fields that set how the physics runs, not what it computes: the buffer
capacities and the graph replay."""

OVERFLOW_BITS = int(
    OverflowType.NEFC
    | OverflowType.NJMAX_NNZ
    | OverflowType.BROADPHASE
    | OverflowType.NARROWPHASE
    | OverflowType.CCD
    | OverflowType.HFIELD
    | OverflowType.NVMAX
    | newton.solvers.SolverMuJoCo.OverflowBits.CONTACT_PIPELINE
    | newton.solvers.SolverMuJoCo.OverflowBits.SOLVER_NCONMAX
)
"""Bits of SolverMuJoCo's per-world overflow mask (``ObservableKind.OVERFLOW``) that mean a full
buffer left constraint rows, contacts or contact candidates out: more than ``njmax`` rows
(``NEFC``), Jacobian non-zeros, broad- or narrow-phase contacts over ``nconmax x num_envs``, CCD
or height-field contacts, island DOFs, and Newton's own contact buffer or its hand-over to
MuJoCo Warp. Solver iteration limits are not among them: those leave nothing out."""


@wp.kernel
def _collect_overflow_kernel(overflow_bits: wp.array[wp.int32], mask: int, overflow: wp.array[bool]):
    world = wp.tid()
    if (overflow_bits[world] & mask) != 0:
        overflow[world] = True


@wp.kernel
def _reset_envs_kernel(
    mask: wp.array[bool],
    initial_q: wp.array2d[float],
    initial_qd: wp.array2d[float],
    joint_q: wp.array2d[float],
    joint_qd: wp.array2d[float],
    joint_f: wp.array2d[float],
    current: wp.array2d[float],
    target_q: wp.array2d[float],
    motor_q_offset: int,
):
    env = wp.tid()
    if not mask[env]:
        return
    for i in range(joint_q.shape[1]):
        joint_q[env, i] = initial_q[env, i]
    for i in range(joint_qd.shape[1]):
        joint_qd[env, i] = initial_qd[env, i]
        joint_f[env, i] = 0.0
    for m in range(current.shape[1]):
        current[env, m] = 0.0
        target_q[env, m] = initial_q[env, motor_q_offset + m]


PASSIVE_OFF_BITS = int(DisableBit.SPRING | DisableBit.DAMPER)
"""MuJoCo disable flags that turn the passive forces off (:attr:`SimConfig.passive_forces`)."""


def configure_solver(solver: newton.solvers.SolverMuJoCo, config: SimConfig) -> None:
    """Set the MuJoCo options of ``config`` that SolverMuJoCo's constructor does not take.

    With ``passive_forces`` off, the spring and damper flags are disabled in the MuJoCo Warp
    model and in its MuJoCo C model (``solver.mj_model``), after checking that the model has no
    passive force to lose.

    Raises:
        ValueError: ``passive_forces`` is off and the model has joint stiffness, damping or
            gravity compensation.
    """
    if config.passive_forces:
        return
    mj = solver.mj_model
    present = [
        name
        for name, values in (
            ("joint stiffness", mj.jnt_stiffness),
            ("joint damping", mj.dof_damping),
            ("gravity compensation", mj.body_gravcomp),
        )
        if values.size and float(abs(values).max()) > 0.0
    ]
    if present:
        raise ValueError(
            f"config.passive_forces=False would drop the model's {', '.join(present)}; set it True"
        )
    mj.opt.disableflags |= PASSIVE_OFF_BITS
    if getattr(solver, "mjw_model", None) is not None:
        solver.mjw_model.opt.disableflags |= PASSIVE_OFF_BITS


def _check_device(device: wp.context.Devicelike) -> wp.context.Device:
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError, KeyError) as exc:
        available = ", ".join(str(d) for d in wp.get_devices())
        raise ValueError(f"device {device!r} is not available (available: {available})") from exc


class A1Sim:
    """``num_envs`` A1 robots, each in its own Newton world, on one device.

    Attributes of interest (all live on ``device`` and are updated in place):

    * :attr:`joint_q`, :attr:`joint_qd` -- per-env views ``(num_envs, 19)`` / ``(num_envs, 18)``
      of the state's joint coordinates [m, quaternion, rad] and velocities [m/s, rad/s];
      the motors start at :data:`~agile_newton.robot.BASE_COORD_COUNT` /
      :data:`~agile_newton.robot.BASE_DOF_COUNT`.
    * :attr:`body_q` -- per-env view ``(num_envs, bodies_per_env)`` of body poses; body 0 is
      the trunk.
    * :attr:`drive` -- the :class:`~agile_newton.actuator.MotorDrive` with the PD targets
      (:attr:`MotorDrive.target_q`) and the per-motor records of the last physics step.

    Args:
        num_envs: Number of envs (worlds); must be positive.
        device: Warp device name, e.g. ``"cpu"`` or ``"cuda:0"``.
        config: Simulation settings.
        course: Course to add to every world. ``None`` gives every world a flat ground box
            (20 m x 4 m, top surface at z = 0).
    """

    def __init__(
        self,
        num_envs: int,
        *,
        device: wp.context.Devicelike = "cpu",
        config: SimConfig = SimConfig(),
        course: CourseSpec | None = None,
    ):
        if not isinstance(num_envs, int) or num_envs <= 0:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if config.action_repeat < 1:
            raise ValueError(f"config.action_repeat must be >= 1, got {config.action_repeat}")
        if not config.contact_gap >= 0.0:
            raise ValueError(f"config.contact_gap must be >= 0, got {config.contact_gap}")
        if config.iterations < 1 or config.ls_iterations < 1:
            raise ValueError(
                f"config.iterations and config.ls_iterations must be >= 1, got {config.iterations}"
                f" and {config.ls_iterations}"
            )
        if not config.tolerance >= 0.0:
            raise ValueError(f"config.tolerance must be >= 0, got {config.tolerance}")
        self.device = _check_device(device)
        self.num_envs = num_envs
        self.config = config
        self.drive = MotorDrive(
            num_envs,
            device=self.device,
            gains=config.pd,
            actuator=config.actuator,
            physics_dt=config.physics_dt,
        )

        world = newton.ModelBuilder()
        world.rigid_gap = config.contact_gap
        add_a1(world, base_height=config.base_height, inertia=config.robot_inertia)
        robot_shape_count = world.shape_count
        self.course_shape_ids: list[int] = []
        if course is not None:
            self.course_shape_ids = add_course(world, course)
        else:
            world.add_shape_box(
                body=-1,
                xform=wp.transform(wp.vec3(0.0, 0.0, -0.5), wp.quat_identity()),
                hx=10.0,
                hy=2.0,
                hz=0.5,
            )
        set_shape_material(world, range(robot_shape_count), config.robot_contact)
        set_shape_material(world, range(robot_shape_count, world.shape_count), config.course_contact)
        self.bodies_per_env = world.body_count

        scene = newton.ModelBuilder()
        scene.replicate(world, num_envs)
        self.model = scene.finalize(device=self.device)
        self.solver = newton.solvers.SolverMuJoCo(
            self.model,
            use_mujoco_contacts=config.use_mujoco_contacts,
            njmax=config.njmax,
            nconmax=config.nconmax,
            kinematic_switchable_roots=False,
            **config.solver_options(),
        )
        configure_solver(self.solver, config)
        kinds = newton.solvers.SolverMuJoCo.ObservableKind
        self._observables = self.solver.observables({kinds.OVERFLOW})
        self.overflow = wp.zeros(num_envs, dtype=bool, device=self.device)
        """Per world, whether a MuJoCo Warp buffer overflowed (:data:`OVERFLOW_BITS`) in a physics
        step since the start of the last :meth:`step`: constraint rows or contacts were left out,
        so the world moved with part of its contacts missing. Updated on the device, no host sync."""
        self.state = self.model.state()
        self.control = self.model.control()
        newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.state)
        if config.use_mujoco_contacts:
            self._collision = None
            self.contacts = None
            # MuJoCo's own contacts are exported here in the step that measures the foot forces
            self._force_contacts = newton.Contacts(self.solver.get_max_contact_count(), 0, device=self.device)
        else:
            self._collision = newton.CollisionPipeline(self.model)
            self.contacts = self._collision.contacts()
            self._force_contacts = self.contacts
        self._force_observables = self.solver.observables(
            {kinds.OVERFLOW, kinds.CONTACT_F}, contacts=self._force_contacts
        )
        self._foot_bodies = toe_spheres(self.model, self.bodies_per_env)[0]
        self._foot_sensor = SensorContact(
            self.model, sensing_shapes=self._toe_shapes(), request_contact_attributes=False
        )
        self.foot_force = self._foot_sensor.total_force.reshape((num_envs, len(self._foot_bodies)))
        """Per env and foot (FR, FL, RR, RL), the contact force on the toe sphere at the end of the
        last policy step [N], world frame, ``(num_envs, 4)`` of ``vec3``: the sum of the solver's
        contact forces on the sphere in the last physics step (zero off the ground). Updated on the
        device, inside the policy step's graph."""

        coords = self.model.joint_coord_count // num_envs
        dofs = self.model.joint_dof_count // num_envs
        self.joint_q = self.state.joint_q.reshape((num_envs, coords))
        self.joint_qd = self.state.joint_qd.reshape((num_envs, dofs))
        self.joint_f = self.control.joint_f.reshape((num_envs, dofs))
        self.body_q = self.state.body_q.reshape((num_envs, self.bodies_per_env))
        self.body_qd = self.state.body_qd.reshape((num_envs, self.bodies_per_env))
        self.initial_q = wp.clone(self.model.joint_q).reshape((num_envs, coords))
        """Per-env joint coordinates that :meth:`reset_envs` restores (the standing pose by default)."""
        self.initial_qd = wp.zeros((num_envs, dofs), dtype=float, device=self.device)
        """Per-env joint velocities that :meth:`reset_envs` restores (at rest by default)."""
        self._graph = None
        self._measuring_feet = False
        self.reset_envs(wp.full(num_envs, True, dtype=bool, device=self.device))

    def _toe_shapes(self) -> list[int]:
        """Global shape index of every toe sphere, env-major, feet in :func:`toe_spheres` order."""
        shape_body = self.model.shape_body.numpy()
        spheres = self.model.shape_type.numpy() == int(newton.GeoType.SPHERE)
        starts = self.model.body_world_start.numpy()
        shapes = []
        for env in range(self.num_envs):
            for body in self._foot_bodies:
                (found,) = np.flatnonzero(spheres & (shape_body == starts[env] + body))
                shapes.append(int(found))
        return shapes

    @property
    def policy_dt(self) -> float:
        """Duration of one policy step [s]."""
        return self.config.physics_dt * self.config.action_repeat

    def physics_step(self) -> None:
        """Advance every env by one physics step: PD, actuator substeps, Newton step."""
        self.drive.compute_pd(
            self.joint_q, self.joint_qd, q_offset=BASE_COORD_COUNT, qd_offset=BASE_DOF_COUNT
        )
        self.drive.apply_actuators(self.joint_qd, self.joint_f, qd_offset=BASE_DOF_COUNT)
        self.newton_step()

    def newton_step(self) -> None:
        """Advance the rigid-body dynamics by one physics step with the forces in ``joint_f``.

        In the last physics step of a policy step the solver also exports its contact forces, and
        :attr:`foot_force` is updated from them.
        """
        measure_feet = self._measuring_feet
        if self._collision is not None:
            self._collision.collide(self.state, self.contacts)
        observables = self._force_observables if measure_feet else self._observables
        contacts = self.contacts
        if measure_feet and self._collision is None:
            contacts = self._force_contacts  # MuJoCo's own contacts are exported into it
        self.solver.step(
            self.state,
            self.state,
            self.control,
            contacts,
            self.config.physics_dt,
            observables=observables,
        )
        wp.launch(
            _collect_overflow_kernel,
            dim=self.num_envs,
            inputs=[observables.overflow, OVERFLOW_BITS],
            outputs=[self.overflow],
            device=self.device,
        )
        if measure_feet:
            self._foot_sensor.update(None, self._force_contacts, observables=observables)

    def _policy_step_launches(self) -> None:
        self.overflow.zero_()
        last = self.config.action_repeat - 1
        try:
            for k in range(self.config.action_repeat):
                self._measuring_feet = k == last
                self.physics_step()
        finally:
            self._measuring_feet = False

    def step(self) -> None:
        """Advance every env by one policy step (``action_repeat`` physics steps).

        With :attr:`SimConfig.graph` the launches are captured into a graph on the first call
        (CUDA or CPU) and the graph is replayed after; the graph holds the arrays it was
        captured with, which every other method updates in place.
        """
        if not self.config.graph:
            self._policy_step_launches()
            return
        if self._graph is None:
            with wp.ScopedCapture(device=self.device) as capture:
                self._policy_step_launches()
            self._graph = capture.graph
        wp.capture_launch(self._graph)

    def reset_envs(self, mask: wp.array) -> None:
        """Put the envs where ``mask`` is true back at :attr:`initial_q` and :attr:`initial_qd`.

        Joint coordinates and velocities, applied forces, actuator currents and PD targets of
        those envs are reset; other envs are untouched. :attr:`overflow` keeps the last step's
        flags (the next :meth:`step` clears them).

        Args:
            mask: Boolean array of shape ``(num_envs,)`` on the sim's device.
        """
        if mask.shape != (self.num_envs,):
            raise ValueError(f"mask must have shape ({self.num_envs},), got {mask.shape}")
        wp.launch(
            _reset_envs_kernel,
            dim=self.num_envs,
            inputs=[
                mask,
                self.initial_q,
                self.initial_qd,
                self.joint_q,
                self.joint_qd,
                self.joint_f,
                self.drive.current,
                self.drive.target_q,
                BASE_COORD_COUNT,
            ],
            device=self.device,
        )
        newton.eval_fk(self.model, self.state.joint_q, self.state.joint_qd, self.state, mask=mask)
