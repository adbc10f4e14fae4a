"""Teach a stage-1 policy an open-loop leap program: record its noisy episodes, then fit PPO to them.

Example::

    python -m train.teach --program results/leap_search/best.json --gap-size 0.5 --out results/teach/gap_0.5
    python -m train.stage --stage 1 --init-from results/teach/gap_0.5/stage_1/best.pt --gap-size 0.5 ...

The program (a ``best.json`` of :mod:`train.leap_search`) runs in a batched
:class:`~agile_newton.env.MentorEnv` of the stage-1 task whose zero action is the program's base
gait; every step, the program's gait reads as a policy action
(:meth:`agile_newton.pmtg.PMTG.action_for_gait`), and the env executes that action plus Gaussian
noise of std ``--noise-std`` (DART: the demonstrations then cover the states a student drifts
into, and show how the teacher recovers from them). Each step records the observation, the
teacher's noise-free action and the reward; the gap start and size of every episode are drawn
from ``--gap-starts`` and ``--gap-sizes`` (uniform), and every env observes ``--mentor``.

A one-member PPO actor-critic of ``--ppo.*`` then fits the recording
(:func:`agile_newton.learn.imitation.fit_demonstrations`): the observation normaliser takes the
recording's statistics, the actor's mean regresses on the teacher's actions, the critic on the
discounted returns. ``OUT/stage_1/best.pt`` is the result, a stage-1 stage result with the
program's PMTG settings, which ``train.stage --init-from`` warm-starts from (with the same
``--pmtg.*``). ``OUT/teach.json`` holds the options, the recording's figures (the teacher's own
cleared rate under the noise, the share of actions clipped to [-1, 1]), the fit's errors, env
steps, wall time, and the student's deterministic evaluation on the stage-1 protocol (gap at 2 m)
and on random gap starts (the stage-2 protocol), at ``--gap-size``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch
import tyro
import warp as wp
from tqdm import tqdm

from agile_newton.errors import OptionError
from agile_newton.leap_controller import LeapController
from agile_newton.learn import PPOConfig, make_trainer
from agile_newton.learn.imitation import ImitationConfig, discounted_returns, fit_demonstrations
from agile_newton.search.program_file import load_leap
from agile_newton.sim import SimConfig
from agile_newton.task import DEFAULT_MENTOR, UniformCurriculum, fixed, make_task
from train import checkpoint
from train.errors import INPUT_ERRORS, exit_on_error
from train.provenance import CODE_KEY, code_revision
from train.stage_result import stage_result

EVALUATION_FIGURES = (
    "cleared_gap_rate", "success_rate", "crossed_gap_rate", "fell_into_gap_rate", "mean_return"
)
"""The figures of the student's evaluations that ``teach.json`` keeps (:func:`train.eval.summarize`)."""


@dataclasses.dataclass(kw_only=True)
class TeachArgs:
    """Options of the teacher."""

    program: Path
    """A leap program file (``best.json`` of ``train.leap_search``)."""
    out: Path = Path("runs/teach")
    """Output directory: ``stage_1/best.pt`` (the student) and ``teach.json``."""
    gap_size: float = 0.9
    """The final gap of the student's stage [m]: its evaluations use it."""
    gap_sizes: tuple[float, float] | None = None
    """Range of the recorded gap sizes [m] (uniform); default: ``gap_size`` alone."""
    gap_starts: tuple[float, float] = (2.0, 3.0)
    """Range of the recorded gap starts [m] (uniform)."""
    mentor: tuple[float, float, float, float, float] = DEFAULT_MENTOR
    """The mentor M1..M5 every recorded env observes."""
    num_envs: int = 256
    """Envs recorded at once."""
    seconds: float = 8.0
    """Recording time per env [s] (episodes of 4 s restart where they end)."""
    noise_std: float = 0.05
    """Std of the Gaussian noise added to the teacher's actions when they are executed."""
    ppo: PPOConfig = dataclasses.field(
        default_factory=lambda: PPOConfig(num_steps_per_env=24, init_noise_std=0.1)
    )
    """The student's network and the PPO settings its stage will train with (its action std)."""
    imitation: ImitationConfig = ImitationConfig()
    """Fitting settings."""
    sim: SimConfig = SimConfig()
    """Simulation settings."""
    eval_episodes: int = 32
    """Episodes of each evaluation of the student."""
    device: str = "cpu"
    """Device for simulation and learning: cpu or cuda:N."""
    seed: int = 0
    """Seed of the recording's noise and gap draws, and of the fit."""

    def validate(self) -> None:
        """Raise :class:`~agile_newton.errors.OptionError` for options that cannot work."""
        for name in ("num_envs", "eval_episodes"):
            if getattr(self, name) < 1:
                raise OptionError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if not self.seconds > 0.0:
            raise OptionError(f"--seconds must be positive, got {self.seconds}")
        if not self.noise_std >= 0.0:
            raise OptionError(f"--noise-std must be >= 0, got {self.noise_std}")
        self.imitation.validate()
        self.ppo.validate()
        try:
            self.task()
        except ValueError as exc:
            raise OptionError(f"--gap-starts / --gap-sizes: {exc}") from None

    def task(self):
        """The recording's task: stage 1 with the gap start and size drawn from their ranges."""
        sizes = self.gap_sizes or (self.gap_size, self.gap_size)
        return dataclasses.replace(
            make_task("1", gap_size=max(sizes)),
            gap_start=UniformCurriculum(low=self.gap_starts[0], high=fixed(self.gap_starts[1])),
            gap_size=UniformCurriculum(low=sizes[0], high=fixed(sizes[1])),
        )


@torch.no_grad()
def record(args: TeachArgs) -> dict:
    """Run the program with action noise; returns the recording (tensors) and its figures."""
    from agile_newton.env import OBS_LAYOUT, MentorEnv

    pmtg, family, theta, data = load_leap(args.program)
    lidar_edge = bool(data.get("search", {}).get("lidar_edge", False))
    env = MentorEnv(
        args.num_envs,
        task=args.task(),
        device=args.device,
        seed=args.seed,
        mentors=np.asarray(args.mentor, np.float32)[None],
        sim_config=args.sim,
        pmtg_config=pmtg,
    )
    dev = env.device
    programs = np.repeat(theta[None], args.num_envs, axis=0)
    control = LeapController(
        family, pmtg.gait, programs, dt=env.dt, device=dev, frequency_range=pmtg.frequency
    )
    gap_start = wp.to_torch(env.course.gap_start)
    gap_size = wp.to_torch(env.course.gap_size)
    view = env.sensor_view
    imu = slice(*OBS_LAYOUT["imu"])
    generator = torch.Generator(device=dev).manual_seed(args.seed)
    steps = max(1, round(args.seconds / env.dt))
    obs = env.reset(seed=args.seed)
    columns = {key: [] for key in ("obs", "action", "reward", "terminated", "truncated")}
    clipped = cleared = episodes = 0
    for _ in tqdm(range(steps), desc="recording", unit="step", leave=False):
        action = control.add_feedback(env.pmtg.action_for_gait(control.gait(), env.dt), obs[:, imu])
        clipped += int((action.abs() > 1.0).any(dim=1).sum())
        noise = args.noise_std * torch.randn(action.shape, generator=generator, device=dev)
        columns["obs"].append(obs.clone())
        columns["action"].append(action.clone())
        obs, reward, terminated, truncated, info = env.step((action + noise).clamp(-1.0, 1.0))
        done = terminated | truncated
        cleared += int((done & info["cleared_gap"]).sum())
        episodes += int(done.sum())
        columns["reward"].append(reward.clone())
        columns["terminated"].append(terminated.clone())
        columns["truncated"].append(truncated.clone())
        # the robot's sensors; the edges as the env reads them where the mentor is observed: the
        # LiDAR's for a program that reads only the LiDAR's edge, the course's otherwise
        edges = {}
        if not lidar_edge:
            near = gap_start - info["trunk_x"]
            edges = {"edge_distance": near, "far_edge_distance": near + gap_size}
        control.sense(view, env.pmtg.phase, **edges)
        control.reset(done)  # the env's reset episodes
    data = {key: torch.stack(values) for key, values in columns.items()}
    data["returns"] = discounted_returns(
        data["reward"], data["terminated"], data["truncated"], gamma=args.ppo.gamma
    )
    return {
        "env": env,
        "pmtg": pmtg,
        "data": data,
        "figures": {
            "env_steps": int(steps * args.num_envs),
            "episodes_ended": episodes,
            "teacher_cleared_rate": cleared / episodes if episodes else float("nan"),
            "clipped_action_share": clipped / (steps * args.num_envs),
        },
    }


def teach(args: TeachArgs) -> dict:
    """Record, fit, save ``OUT/stage_1/best.pt`` and evaluate it; returns ``teach.json``'s content."""
    from train.eval import EvalArgs, evaluate

    args.validate()
    checkpoint.check_writable(args.out / "stage_1", what="--out directory")
    start = time.perf_counter()
    recording = record(args)
    data, env = recording["data"], recording["env"]
    trainer = make_trainer("ppo", env, config=dataclasses.replace(args.ppo), seed=args.seed)
    flat = {key: data[key].reshape(-1, *data[key].shape[2:]) for key in ("obs", "action", "returns")}
    fit = fit_demonstrations(
        trainer, flat["obs"], flat["action"], flat["returns"], config=args.imitation, seed=args.seed
    )
    code = code_revision()
    result = stage_result(
        algo="ppo",
        stage="1",
        course="gap",
        member=0,
        policy=trainer.member_state_dict(0),
        mentor=np.asarray(args.mentor),
        config=args.ppo,
        sim=args.sim,
        pmtg=recording["pmtg"],
        eval_return=float("nan"),
        code=code,
    )
    best = args.out / "stage_1" / "best.pt"
    checkpoint.save(result, best)
    evaluations = {}
    for protocol in ("1", "2"):
        summary = evaluate(
            EvalArgs(checkpoint=best, stage=protocol, gap_size=args.gap_size, episodes=args.eval_episodes,
                     num_envs=args.eval_episodes, device=args.device, seed=args.seed)
        )
        evaluations[protocol] = {key: summary[key] for key in EVALUATION_FIGURES}
    out = {
        "args": json.loads(json.dumps(dataclasses.asdict(args), default=str)),
        "recording": recording["figures"],
        "fit": fit,
        "evaluation": evaluations,
        "wall_s": time.perf_counter() - start,
        CODE_KEY: code,
    }
    checkpoint.save_json(out, args.out / "teach.json")
    return out


def main(argv: list[str] | None = None) -> None:
    """Command line: record a leap program's episodes, fit a student policy, evaluate it."""
    args = tyro.cli(TeachArgs, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(catch=INPUT_ERRORS):
        out = teach(args)
    rec, fit = out["recording"], out["fit"]
    print(
        f"teacher cleared {rec['teacher_cleared_rate']:.2f} of its noisy episodes "
        f"({rec['env_steps']} env steps, {rec['clipped_action_share']:.1%} of actions clipped); "
        f"fit: action MSE {fit['action_mse']:.4f}, value MSE {fit['value_mse']:.3f}"
    )
    for protocol, summary in out["evaluation"].items():
        rate = summary["cleared_gap_rate"]
        print(f"student, stage-{protocol} protocol at {args.gap_size:g} m: cleared {rate:.2f}")
    print(f"student in {args.out / 'stage_1' / 'best.pt'}")


if __name__ == "__main__":
    main()
