"""Replayed starts (``TaskConfig.replay_starts``): episodes that start from a state an earlier one stored.

:class:`ReplayStarts` is the env's term for them. In a step it stores the state of each episode that
has just come near its gap in its member's :class:`~agile_newton.state_bank.StateBank`
(:meth:`ReplayStarts.store`); at a reset it draws the envs that start from a stored state
(:meth:`ReplayStarts.draw`), resets the simulation with their robots in it
(:meth:`ReplayStarts.reset_robots`) and gives them the rest of their state after the env's other
resets (:meth:`ReplayStarts.continue_episodes`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import warp as wp

from .edge_sensing import LidarEdge
from .leap_controller import LeapController
from .pmtg import ACTION_DIM, PMTG
from .robot import BASE_COORD_COUNT, MOTOR_COUNT
from .sim import A1Sim
from .state_bank import StateBank
from .task import TaskConfig
from .terminations import Trunk


def _column_slices(columns: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    """The slice of each named column in a row of columns of these widths, in order."""
    ends = np.cumsum([width for _, width in columns])
    return {name: slice(int(end) - width, int(end)) for (name, width), end in zip(columns, ends, strict=True)}


REPLAY_COLUMNS = _column_slices(
    (
        ("q", BASE_COORD_COUNT + MOTOR_COUNT),
        ("qd", BASE_COORD_COUNT - 1 + MOTOR_COUNT),
        ("current", MOTOR_COUNT),
        ("phase", 1),
        ("prev_action", ACTION_DIM),
        ("episode_step", 1),
        ("edge", 1),
        ("run_up", LeapController.RUN_UP_WIDTH),
    )
)
"""Columns of a stored state: joint coordinates (the trunk's x relative to the near edge), joint
velocities, motor currents, PMTG phase, previous action, episode step, the LiDAR edge's distance
ahead of the trunk, and with a leap program the program's run-up."""
REPLAY_WIDTH = REPLAY_COLUMNS["run_up"].stop
"""Floats per stored state."""


class ReplayedStarts(NamedTuple):
    """The envs a reset starts from stored states (:meth:`ReplayStarts.draw`)."""

    replayed: torch.Tensor
    """``(E,)`` bool: the env is reset and starts from a stored state."""
    rows: torch.Tensor
    """The stored state of each env, ``(E, REPLAY_WIDTH)`` (valid where ``replayed``)."""


class ReplayStarts:
    """Each member's stored states, and the episodes that start from them.

    The tensors are the env's own, which it changes in place: a stored state is read from them, and
    a replayed start written into them.

    Args:
        task: The env's task (``replay_starts``, ``replay_start_distance``).
        population: Number of members (P); member ``p`` owns envs ``[p E/P, (p+1) E/P)``.
        sim: The simulation (its joint state, motor currents and initial state).
        pmtg: The env's trajectory generator (its phase).
        prev_action: The env's previous action, ``(E, ACTION_DIM)``.
        episode_step: The env's episode steps, ``(E,)`` int64.
        edge: The near edge the env's LiDAR locates (its distance ahead).
        gap_start: Each env's gap start [m], ``(E,)``, a view the course moves in place.
    """

    DRAWS = 2
    """Uniform draws per env a reset takes for :meth:`draw`."""

    def __init__(
        self,
        task: TaskConfig,
        population: int,
        *,
        sim: A1Sim,
        pmtg: PMTG,
        prev_action: torch.Tensor,
        episode_step: torch.Tensor,
        edge: LidarEdge,
        gap_start: torch.Tensor,
    ):
        e = gap_start.shape[0]
        device = gap_start.device
        self.task = task
        self.bank = StateBank(population, REPLAY_WIDTH, device=device)
        """Each member's stored states."""
        self._sim = sim
        self._q = wp.to_torch(sim.joint_q)
        self._qd = wp.to_torch(sim.joint_qd)
        self._current = wp.to_torch(sim.drive.current)
        self._initial_q = wp.to_torch(sim.initial_q)
        self._initial_qd = wp.to_torch(sim.initial_qd)
        self._pmtg = pmtg
        self._prev_action = prev_action
        self._episode_step = episode_step
        self._edge = edge
        self._gap_start = gap_start
        self._member = torch.arange(e, device=device) // (e // population)
        self._passed = torch.zeros(e, dtype=torch.bool, device=device)

    def store(self, trunk: Trunk, done: torch.Tensor, leap: LeapController | None) -> None:
        """Store the state of each episode that has just come near its gap in its member's bank.

        An episode still running (not ``done``), within ``task.replay_start_distance`` of its near
        edge for the first time, and with its leap program (if any) not fired: its row has the
        trunk's x relative to the edge.
        """
        passed = trunk.x >= self._gap_start - self.task.replay_start_distance
        store = passed & ~self._passed & ~done & trunk.sound
        self._passed |= passed
        if leap is not None:
            store &= leap.trigger_step < 0
        if not store.any():
            return
        q = self._q.clone()
        q[:, 0] -= self._gap_start
        columns = {
            "q": q,
            "qd": self._qd,
            "current": self._current,
            "phase": self._pmtg.phase[:, None],
            "prev_action": self._prev_action,
            "episode_step": self._episode_step[:, None].float(),
        }
        columns["edge"] = self._edge.distance[:, None]
        if leap is not None:
            columns["run_up"] = leap.run_up_state()
        row = torch.zeros(q.shape[0], REPLAY_WIDTH, device=q.device)
        for name, value in columns.items():
            row[:, REPLAY_COLUMNS[name]] = value
        self.bank.add(self._member[store], row[store])

    def draw(self, mask: torch.Tensor, u: torch.Tensor) -> ReplayedStarts:
        """The envs in ``mask`` that start from a stored state, each with probability ``task.replay_starts``.

        Args:
            mask: ``(E,)`` bool, the envs being reset.
            u: Uniform draws in [0, 1), ``(DRAWS, E)``: whether to replay, and which stored state.
        """
        rows, stored = self.bank.sample(self._member, u[1])
        return ReplayedStarts(mask & stored & (u[0] < self.task.replay_starts), rows)

    def reset_robots(self, env_mask: wp.array, starts: ReplayedStarts, new_gap_start: torch.Tensor) -> None:
        """Reset the simulation's envs in ``env_mask``, the replayed ones to their stored robot state.

        The stored coordinates are moved onto the envs' new gaps (``new_gap_start`` [m], ``(E,)``);
        the simulation's initial state stays as it was for the other resets.
        """
        replayed, rows = starts
        if not replayed.any():
            self._sim.reset_envs(env_mask)
            return
        kept = self._initial_q.clone(), self._initial_qd.clone()
        q = rows[:, REPLAY_COLUMNS["q"]].clone()
        q[:, 0] += new_gap_start  # stored relative to the near edge
        self._initial_q.copy_(torch.where(replayed[:, None], q, kept[0]))
        self._initial_qd.copy_(torch.where(replayed[:, None], rows[:, REPLAY_COLUMNS["qd"]], kept[1]))
        self._sim.reset_envs(env_mask)
        self._initial_q.copy_(kept[0])
        self._initial_qd.copy_(kept[1])

    def continue_episodes(
        self, mask: torch.Tensor, starts: ReplayedStarts, leap: LeapController | None
    ) -> None:
        """Start the episodes of the envs in ``mask``; give the replayed ones the rest of their stored state.

        After the env's other resets: the motor currents, the PMTG phase, the previous action, the
        episode's clock, the LiDAR edge's distance and the leap program's run-up. A replayed episode
        stores no state again.
        """
        replayed, rows = starts
        self._passed.masked_fill_(mask, False)
        where = replayed[:, None]
        columns = REPLAY_COLUMNS
        self._current.copy_(torch.where(where, rows[:, columns["current"]], self._current))
        phase = self._pmtg.phase
        phase.copy_(torch.where(replayed, rows[:, columns["phase"]][:, 0], phase))
        self._prev_action.copy_(torch.where(where, rows[:, columns["prev_action"]], self._prev_action))
        step = rows[:, columns["episode_step"]][:, 0].round().long()
        self._episode_step.copy_(torch.where(replayed, step, self._episode_step))
        self._passed |= replayed
        if leap is not None:
            leap.start_run_up(replayed, rows[:, columns["run_up"]])
        distance = self._edge.distance
        distance.copy_(torch.where(replayed, rows[:, columns["edge"]][:, 0], distance))
