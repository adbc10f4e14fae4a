"""Population-batched learners: P independent policies trained in one batched environment.

One concern per module, as rsl_rl splits algorithm, storage and runner:

* :mod:`~agile_newton.learn.ppo` and :mod:`~agile_newton.learn.ars`, the algorithms (they step
  no env);
* :mod:`~agile_newton.learn.runner`, the env stepping of a training iteration and an evaluation,
  which needs of an algorithm only the protocols it names;
* :mod:`~agile_newton.learn.storage`, PPO's rollout storage;
* :mod:`~agile_newton.learn.optimizer`, Adam and gradient clipping per member;
* :mod:`~agile_newton.learn.networks` and :mod:`~agile_newton.learn.normalizer`, the stacked
  networks and observation statistics;
* :mod:`~agile_newton.learn.first_episodes`, the first episode of every env (ARS's rollouts and
  every evaluation);
* :mod:`~agile_newton.learn.trainer`, the interface all learners share, the trainers that join an
  algorithm and the runner (:class:`PPOTrainer`, :class:`ARSTrainer`), :func:`make_trainer`, and
  the joining and splitting of member-first states;
* :mod:`~agile_newton.learn.vec_env`, the environment interface they expect;
* :mod:`~agile_newton.learn.options`, the checks of their options.

The training runs (workers, stages, the pipeline) are in ``train/``.
"""

from agile_newton.learn.ars import ARS, ARSConfig
from agile_newton.learn.first_episodes import EpisodeOutcome, run_first_episodes
from agile_newton.learn.ppo import PPO, PPOConfig
from agile_newton.learn.trainer import (
    ALGORITHMS,
    Algorithm,
    ARSTrainer,
    PPOTrainer,
    Trainer,
    TrainerConfig,
    concat_member_states,
    make_trainer,
    slice_member_state,
)
from agile_newton.learn.vec_env import EnvSpec, VecEnv

__all__ = [
    "ALGORITHMS",
    "ARS",
    "ARSConfig",
    "ARSTrainer",
    "Algorithm",
    "EnvSpec",
    "EpisodeOutcome",
    "PPO",
    "PPOConfig",
    "PPOTrainer",
    "Trainer",
    "TrainerConfig",
    "VecEnv",
    "concat_member_states",
    "make_trainer",
    "run_first_episodes",
    "slice_member_state",
]
