"""The top-speed benchmark keeps its fastest member as a stage result that it can evaluate again."""

import json

import pytest

from benchmarks import top_speed
from train.stage_result import load_checkpoint


@pytest.mark.slow
def test_fastest_member_is_kept_and_evaluated(tmp_path):
    out, report = tmp_path / "run", tmp_path / "speed.json"
    top_speed.main(
        [
            "--iterations",
            "1",
            "--population",
            "2",
            "--envs-per-member",
            "4",
            "--eval-every",
            "1",
            "--ppo.num-mini-batches",
            "1",
            "--out",
            str(out),
            "--json",
            str(tmp_path / "train.json"),
        ]
    )
    trained = json.loads((tmp_path / "train.json").read_text())
    assert [e["iteration"] for e in trained["evaluations"]] == [0, 1]
    assert len(trained["learning"]["kl"]) == 1 and len(trained["learning"]["action_std_tg"][0]) == 2
    policy = load_checkpoint(out / "best.pt")
    assert policy.stage == "baseline" and policy.member in (0, 1)
    top_speed.main(["--evaluate", str(out / "best.pt"), "--eval-envs-per-member", "2", "--json", str(report)])
    result = json.loads(report.read_text())
    assert result["episodes"] == 2 and len(result["mean_speed_by_episode"]) == 2
    best = max(max(e["mean_speed_by_member"]) for e in trained["evaluations"])
    # the same policy from the same start: the same episode up to float rounding, which a world batched with
    # other worlds does differently (MuJoCo Warp iterates every world's solver until the last converges)
    assert result["mean_speed"] == pytest.approx(best, rel=0.1)


def test_evaluate_refuses_a_missing_file(tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        top_speed.main(["--evaluate", str(tmp_path / "none.pt")])
    assert exit_info.value.code == 2
