"""Export a trained policy to ONNX: raw observation in, action out, normaliser folded in.

Example::

    python -m train.export_onnx --checkpoint runs/gap                  # writes runs/gap/stage_3/policy.onnx
    python -m train.export_onnx --checkpoint runs/gap/stage_1/best.pt --out stage1.onnx

The graph maps ``obs`` (``batch x 437`` float32, the env's raw observation; layout in
:mod:`agile_newton.env`) to ``action`` (``batch x 15`` float32): the deterministic action (the
Gaussian mean for PPO, the unperturbed policy for ARS), clipped to [-1, 1] as the env applies
it. The file is written to a temporary name, run with onnxruntime on random observations and
compared with the torch policy; only if they differ by at most ``--tolerance`` is it renamed into
place (a failed export leaves an existing file as it was). The model's
metadata holds the algorithm, stage, course, mentor and observation layout (JSON).
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch
import tyro

from agile_newton.learn import Trainer
from agile_newton.task import Stage
from train.errors import INPUT_ERRORS, exit_on_error
from train.stage_result import PolicyCheckpoint, load_checkpoint

CHECK_SAMPLES = 256
"""Random observations the onnxruntime check runs."""


class DeterministicPolicy(torch.nn.Module):
    """A one-member trainer's deterministic policy as a module: raw ``(B, obs_dim)`` -> ``(B, action_dim)``.

    Normalisation (when the trainer uses it), the network and the env's action clip to [-1, 1]
    are in one graph.

    Args:
        trainer: A trainer with population 1.
    """

    def __init__(self, trainer: Trainer):
        super().__init__()
        if trainer.population != 1:
            raise ValueError(f"export needs a one-member trainer, got population {trainer.population}")
        self.policy = trainer.inference_policy()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions for raw observations ``obs`` of shape ``(B, obs_dim)``."""
        return self.policy(obs).clamp(-1.0, 1.0)


@dataclasses.dataclass(kw_only=True)
class OnnxArgs:
    """Options of an ONNX export."""

    checkpoint: Path
    """A stage result (best.pt) or a run directory (takes stage_3/best.pt, else the latest stage present)."""
    out: Path | None = None
    """Output file; default: policy.onnx next to the checkpoint."""
    stage: Stage | None = None
    """Stage whose result to take from a run directory."""
    tolerance: float = 1e-5
    """Largest accepted difference between onnxruntime and torch actions."""
    seed: int = 0
    """Seed of the check's random observations."""


def check_observations(trainer: Trainer, count: int, *, seed: int) -> torch.Tensor:
    """Random raw observations around the policy's normaliser statistics (mean +- 3 std)."""
    g = torch.Generator().manual_seed(seed)
    mean = trainer.normalizer.mean[0].cpu()
    std = trainer.normalizer.std[0].cpu()
    return mean + std * (6.0 * torch.rand(count, mean.shape[0], generator=g) - 3.0)


def export_onnx(
    policy: PolicyCheckpoint, path: str | Path, *, tolerance: float = 1e-5, seed: int = 0
) -> float:
    """Write ``policy`` as ONNX and check it against torch with onnxruntime.

    Args:
        policy: The stage result.
        path: Output ``.onnx`` file.
        tolerance: Largest accepted absolute action difference.
        seed: Seed of the check's observations.

    Returns:
        The largest absolute difference between onnxruntime and torch actions.

    Raises:
        ValueError: The outputs differ by more than ``tolerance`` (``path`` is left as it was).
    """
    import onnx
    import onnxruntime

    from agile_newton.env import OBS_LAYOUT

    path = Path(path)
    trainer = policy.trainer("cpu")
    module = DeterministicPolicy(trainer).eval()
    obs = check_observations(trainer, CHECK_SAMPLES, seed=seed)
    program = torch.onnx.export(module, (obs[:2],), dynamo=True, input_names=["obs"], output_names=["action"],
                                dynamic_shapes=({0: torch.export.Dim("batch")},), external_data=False,
                                verbose=False)
    model = program.model_proto
    onnx.helper.set_model_props(model, {
        "algo": policy.algo, "stage": policy.stage, "course": policy.course, "source": str(policy.path),
        "mentor": json.dumps([float(v) for v in policy.mentor]), "obs_layout": json.dumps(OBS_LAYOUT),
        "action": "PMTG parameters and joint residuals in [-1, 1] (agile_newton.pmtg), added to the "
                  "gait program of pmtg (if any) before the TG map",
        "pmtg": json.dumps(dataclasses.asdict(policy.pmtg)),
    })
    path.parent.mkdir(parents=True, exist_ok=True)
    # checked in a temporary file, renamed into place only if it passes: a failed export keeps the old file
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        onnx.save(model, tmp)
        session = onnxruntime.InferenceSession(tmp, providers=["CPUExecutionProvider"])
        (actions,) = session.run(["action"], {"obs": obs.numpy()})
        expected = trainer.act_deterministic(obs).clamp(-1.0, 1.0).numpy()
        error = float(np.abs(actions - expected).max())
        if not error <= tolerance:
            raise ValueError(
                f"{path}: onnxruntime and torch actions differ by {error:.3g} > {tolerance:g}; not written"
            )
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return error


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def main(argv: list[str] | None = None) -> None:
    """Command line: export a stage result's policy to ONNX and report its difference from torch."""
    import warp as wp

    args = tyro.cli(OnnxArgs, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(catch=INPUT_ERRORS):
        policy = load_checkpoint(args.checkpoint, stage=args.stage)
        out = args.out or policy.path.with_name("policy.onnx")
        error = export_onnx(policy, out, tolerance=args.tolerance, seed=args.seed)
    print(f"wrote {out} ({policy.algo}, stage {policy.stage}, {policy.course}); onnxruntime vs torch: "
          f"max |difference| {error:.2e} over {CHECK_SAMPLES} observations (tolerance {args.tolerance:g})")


if __name__ == "__main__":
    main()
