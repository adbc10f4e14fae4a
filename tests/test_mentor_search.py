"""The mentor's checkpoint in the leap search: its bonus, the mentor groups and their ranking, the search."""

import csv
import json
import math

import numpy as np
import pytest
import torch
import warp as wp

from agile_newton.env import MentorEnv
from agile_newton.leap_program import LeapFamily
from agile_newton.pmtg import GAIT_DIM, PMTGConfig
from agile_newton.search.algorithm import algorithm_from_state, make_algorithm
from agile_newton.search.leap_runner import LeapRunner, layouts
from agile_newton.search.mentor_checkpoint import (
    CheckpointTally,
    MentorCheckpointConfig,
    MentorGroups,
    mentor_groups,
    mentor_targets,
    shaped_score,
)
from agile_newton.task import LEAP_MENTOR_RANGES, WALKING_HEIGHT, make_task
from train import leap_search

MENTOR = (0.5, 0.3, 0.2, 0.05, 0.12)
SEARCH = [
    "--seconds", "0.3", "--family.trigger-distance", "1.9", "1.9", "--gap-starts", "2.0",
    "--gap-sizes", "0.5", "--population", "4", "--starts", "2", "--generations", "2",
    "--final-candidates", "2",
]  # fmt: skip
R = LEAP_MENTOR_RANGES
BOUNDS = np.array([R.m1, R.m2, R.m3, R.m4, R.m5])
MENTOR_OPTIONS = ["--mentor-checkpoint", "--mentor.groups", "2", "--mentor.interval", "1"]


def _tally(paths: np.ndarray, counted: np.ndarray, mentors=MENTOR, gap=(2.0, 0.9)) -> CheckpointTally:
    """A tally of the trunk ``paths`` ``(T, E, 3)``, steps counted where ``counted`` ``(T, E)``."""
    n = paths.shape[1]
    tally = CheckpointTally(
        torch.tensor([mentors] * n, dtype=torch.float32), torch.full((n,), gap[0]), torch.full((n,), gap[1])
    )
    for position, alive in zip(paths, counted, strict=True):
        tally.update(torch.as_tensor(position, dtype=torch.float32), torch.as_tensor(alive))
    return tally


def test_the_bonus_is_paid_once_where_the_trunk_passes_the_target_and_not_otherwise():
    m1, m2, m3, m4, radius = MENTOR
    cx, cz = 2.0 + 0.9 * m1 + m2, WALKING_HEIGHT + 0.9 * m3 + m4
    steps = 120
    x = np.linspace(1.5, 3.5, steps)  # 1.7 cm a step: many steps within the radius
    z = np.full(steps, cz)
    through = np.stack((x, np.zeros(steps), z), axis=1)
    above = through + [0.0, 0.0, radius + 0.02]  # passes just outside the radius
    beside = through + [0.0, radius - 0.02, 0.0]  # just inside, to the side
    back_and_forth = through.copy()  # through the target, back, and through it again
    back_and_forth[:, 0] = np.concatenate((np.linspace(1.5, 3.2, 60), np.linspace(3.2, 2.3, 30), x[-30:]))
    later = through.copy()
    paths = np.stack((through, above, beside, back_and_forth, later), axis=1)
    counted = np.ones((steps, 5), dtype=bool)
    counted[40:, 4] = False  # its first episode ended before the trunk came near the target
    assert (np.linalg.norm(through - [cx, 0.0, cz], axis=1) <= radius).sum() > 10
    near = np.linalg.norm(back_and_forth - [cx, 0.0, cz], axis=1) <= radius
    assert (near[1:] & ~near[:-1]).sum() == 2  # it comes within the radius twice
    tally = _tally(paths, counted)
    assert tally.reached.tolist() == [True, False, True, True, False]
    score = np.array([[0.2, -0.5, 0.1, 0.3, -0.1]])
    bonus = shaped_score(score, tally.reached.numpy()[None], 0.7) - score
    np.testing.assert_allclose(bonus, [[0.7, 0.0, 0.7, 0.7, 0.0]])  # once, however long it stays


def test_the_targets_are_the_envs_mentor_targets():
    mentors = LEAP_MENTOR_RANGES.sample(2, np.random.default_rng(0))
    env = MentorEnv(4, population=2, task=make_task("1"), mentors=mentors)
    env.reset(seed=0)
    gap_start, gap_size = wp.to_torch(env.course.gap_start), wp.to_torch(env.course.gap_size)
    mine = mentor_targets(torch.as_tensor(np.repeat(mentors, 2, axis=0)), gap_start, gap_size)
    torch.testing.assert_close(mine, env.mentor_target())


def test_the_runner_finds_the_checkpoint_on_the_trunks_own_path_and_runs_the_same_with_it():
    args = leap_search.Args(seconds=0.4, gap_starts=(2.0,))
    family = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5))
    path = []
    runner = LeapRunner(
        2, args, PMTGConfig(gait=tuple(np.linspace(-0.07, 0.07, GAIT_DIM))), family,
        observers=[lambda env, info, alive, done: path.append(wp.to_torch(env.sim.joint_q)[:, :3].clone())],
    )  # fmt: skip
    layout = layouts((2.0,), (0.9,), 1)
    programs = np.zeros((2, family.dim))
    plain = runner.run(programs, layout, np.random.default_rng(0), seed=0)
    steps = runner.env_steps
    point = path[len(path) // 2][0].numpy()  # a point the first program's trunk passed
    radius = float(abs(point[1])) + 0.02  # the target lies on the course's centre line
    on_path = (0.0, point[0] - 2.0, 0.0, point[2] - WALKING_HEIGHT, radius)
    above = (0.0, point[0] - 2.0, 0.0, point[2] - WALKING_HEIGHT + 1.0, radius)
    mentors = np.array([on_path, above])
    shaped = runner.run(programs, layout, np.random.default_rng(0), seed=0, mentors=mentors)
    assert shaped["checkpoint"].tolist() == [[True], [False]]
    assert "checkpoint" not in plain
    assert runner.env_steps == 2 * steps  # the same steps: the checkpoint changes nothing in the run
    for key, value in plain.items():
        np.testing.assert_array_equal(shaped[key], value)


def _groups(config: MentorCheckpointConfig, *, population=8, dim=3, seed=0) -> MentorGroups:
    base = make_algorithm(
        "cem", np.zeros(dim), 0.5, population=population, elite_count=2, min_std=0.05,
        rng=np.random.default_rng(seed), first=np.zeros(dim), rngs={"layouts": np.random.default_rng(1)},
    )  # fmt: skip
    return mentor_groups(base, config, 0.25, seed)


def _result(programs: np.ndarray, rng: np.random.Generator, starts: int = 3) -> dict:
    """A synthetic run: the score rises with the first number, the checkpoint comes with the second."""
    score = programs[:, :1] + 0.01 * rng.standard_normal((len(programs), starts))
    return {
        "score": score,
        "cleared": score > 0.3,
        "checkpoint": np.repeat(programs[:, 1:2] > 0.0, starts, axis=1),
    }


def test_groups_are_ranked_on_the_unshaped_score_and_the_worst_takes_the_best():
    groups = _groups(MentorCheckpointConfig(groups=4, interval=1, bonus=10.0, ranking="score"))
    assert [g.population for g in groups.groups] == [2, 2, 2, 2] and groups.population == 8
    before = groups.mentors.copy()
    programs = groups.ask()
    score = np.repeat([[-1.0], [-0.5], [0.0], [0.5]], 2, axis=0) * np.ones((8, 3))  # group 3 scores best
    reached = np.zeros((8, 3), dtype=bool)
    reached[:2] = True  # group 0 alone reaches its checkpoint: the best by the shaped score
    run = {"score": score, "cleared": score > 9.0, "checkpoint": reached}
    fitness, order = groups.tell_run(programs, run)
    np.testing.assert_array_equal(fitness, score.mean(1))  # unshaped
    assert order[0] in (6, 7)
    assert groups.groups[3].archive.ranked()[0][0] == pytest.approx(0.5)
    ranking = groups.rankings[-1]
    assert ranking["order"] == [0, 1, 2, 3]  # worst first, on the unshaped score: group 0 is the worst
    assert [(e["target"], e["source"]) for e in ranking["exploits"]] == [(0, 3)]
    np.testing.assert_array_equal(groups.groups[0].mean, groups.groups[3].mean)  # the best's state ...
    assert groups.groups[0].archive.state_dict() == groups.groups[3].archive.state_dict()
    assert not np.array_equal(groups.groups[0].ask(), groups.groups[3].ask())  # ... with its own draws
    assert not np.array_equal(groups.mentors[0], before[3])  # a perturbed copy of the best's mentor
    assert (np.abs(groups.mentors[0] - before[3]) <= 0.5 * (BOUNDS[:, 1] - BOUNDS[:, 0])).all()
    np.testing.assert_array_equal(groups.mentors[1:], before[1:])
    assert groups.archive.ranked()[0][0] == pytest.approx(0.5)  # the search's archive: unshaped
    assert groups.columns()["ranking"] == "0 1 2 3" and groups.columns()["exploit"] == "0<3"


def test_cleared_ranking_puts_the_groups_that_clear_first():
    groups = _groups(MentorCheckpointConfig(groups=2, interval=2, ranking="cleared"))
    score = np.repeat([[1.0], [0.5]], 4, axis=0) * np.ones((8, 3))
    cleared = np.repeat([[False], [True]], 4, axis=0) * np.ones((8, 3), dtype=bool)
    reached = np.zeros((8, 3), dtype=bool)
    for generation in range(2):
        groups.tell_run(groups.ask(), {"score": score, "cleared": cleared, "checkpoint": reached})
        assert len(groups.rankings) == generation  # every second generation
    assert groups.rankings[0]["order"] == [0, 1] and groups.rankings[0]["exploits"][0]["source"] == 1


def test_mentor_groups_rebuilt_from_their_state_go_on_as_they_would_have():
    config = MentorCheckpointConfig(groups=2, interval=2)

    def generations(groups, count):
        out = []
        for _ in range(count):
            programs = groups.ask()
            groups.tell_run(programs, _result(programs, groups.rng))
            groups.rows.append({"generation": groups.generation, **groups.columns()})
            out.append(programs)
        return out

    whole = _groups(config)
    straight = generations(whole, 5)
    stopped = _groups(config)
    first = generations(stopped, 3)
    resumed = algorithm_from_state(json.loads(json.dumps(stopped.state_dict())))
    assert isinstance(resumed, MentorGroups) and resumed.generation == 3
    rest = generations(resumed, 2)
    for a, b in zip(straight, first + rest, strict=True):
        np.testing.assert_array_equal(a, b)
    assert json.dumps(whole.state_dict()) == json.dumps(resumed.state_dict())
    assert len(whole.rankings) == 2
    assert ((whole.mentors >= BOUNDS[:, 0] - 1e-6) & (whole.mentors <= BOUNDS[:, 1] + 1e-6)).all()


def _rows(path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_a_search_with_the_checkpoint_runs_the_env_steps_of_one_without_it(tmp_path, capsys):
    plain, shaped = tmp_path / "plain", tmp_path / "shaped"
    leap_search.main([*SEARCH, "--out", str(plain)])
    leap_search.main([*SEARCH, *MENTOR_OPTIONS, "--out", str(shaped)])
    out = capsys.readouterr().out
    assert "mentors g0 [" in out and "ranked g" in out
    a, b = (json.loads((d / "best.json").read_text()) for d in (plain, shaped))
    assert a["env_steps"] == b["env_steps"] == 2 * (4 * 2 * 30) + 4 * 2 * 30  # 0.3 s: no episode ends early
    assert [r["env_steps"] for r in _rows(plain / "generations.csv")] == [
        r["env_steps"] for r in _rows(shaped / "generations.csv")
    ]
    assert "mentors" not in a and "group0_m1" not in _rows(plain / "generations.csv")[0]
    mentors = b["mentors"]
    assert mentors["groups"] == 2 and len(mentors["mentors"]) == 2 and len(mentors["rankings"]) == 2
    row = _rows(shaped / "generations.csv")[-1]
    assert {"group0_m5", "group1_score", "group1_checkpoint", "ranking", "exploit"} <= set(row)
    assert row["ranking"] in ("0 1", "1 0")
    assert math.isfinite(b["score"]) and b["score"] < 1.0  # unshaped: no checkpoint bonus in it


@pytest.mark.parametrize(
    "argv, message",
    [
        ([*MENTOR_OPTIONS[:1], "--mentor.groups", "3"], "--mentor.groups (3) must be a positive divisor"),
        ([*MENTOR_OPTIONS, "--mentor.interval", "0"], "--mentor.interval must be >= 1"),
        ([*MENTOR_OPTIONS, "--mentor.bonus", "-1"], "--mentor.bonus must be finite and non-negative"),
        ([*MENTOR_OPTIONS, "--mentor.ranges.m5", "0", "0.1"], "the radius) must be positive"),
        ([*MENTOR_OPTIONS, "--algorithm", "cma"], "--mentor-checkpoint needs --algorithm cem"),
    ],
)
def test_a_bad_mentor_option_is_one_error_line(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        leap_search.main([*SEARCH, *argv, "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and message in err[0]
