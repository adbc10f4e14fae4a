"""Paired comparison of evaluations: Wilson intervals, the exact McNemar test, pooling, refusals."""

import json

import pytest

from agile_newton.errors import UserError
from train.compare import compare, main, mcnemar_exact, wilson_interval


def _eval(path, outcomes, *, starts=None, touched=None):
    n = len(outcomes)
    episodes = [
        {"gap_start": (starts or [2.0 + 0.01 * i for i in range(n)])[i], "outcome": o,
         "hurdle_touched": bool(touched and touched[i])}
        for i, o in enumerate(outcomes)
    ]  # fmt: skip
    path.write_text(json.dumps({"per_episode": episodes}))
    return path


def test_wilson_interval_and_exact_mcnemar_match_their_textbook_values():
    lo, hi = wilson_interval(81, 100)
    assert lo == pytest.approx(0.7222, abs=1e-4) and hi == pytest.approx(0.8749, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 32)  # all five discordant pairs one way
    assert mcnemar_exact(9, 13) == pytest.approx(0.5235, abs=1e-4)
    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(4, 4) == 1.0


def test_pairs_pool_episode_by_episode_and_clean_success_drops_the_touches(tmp_path):
    a0 = _eval(tmp_path / "a0.json", ["success", "success", "fell_into_gap"], touched=[True, False, False])
    b0 = _eval(tmp_path / "b0.json", ["success", "fell_over", "success"])
    a1 = _eval(tmp_path / "a1.json", ["success", "success"])
    b1 = _eval(tmp_path / "b1.json", ["fell_over", "fell_over"])
    out = compare([(a0, b0), (a1, b1)])
    assert (
        out["episodes"] == 5
        and out["a_rate"] == pytest.approx(4 / 5)
        and out["b_rate"] == pytest.approx(2 / 5)
    )
    assert (out["only_a"], out["only_b"]) == (3, 1)
    clean = compare([(a0, b0)], metric="clean_success")
    assert clean["a_rate"] == pytest.approx(1 / 3) and (clean["only_a"], clean["only_b"]) == (1, 2)


def test_episodes_that_differ_or_files_without_them_are_refused_in_one_line(tmp_path, capsys):
    a = _eval(tmp_path / "a.json", ["success", "success"])
    b = _eval(tmp_path / "b.json", ["success", "success"], starts=[2.0, 2.5])
    with pytest.raises(UserError, match="not evaluated on the same episodes"):
        compare([(a, b)])
    (tmp_path / "bare.json").write_text(json.dumps({"success_rate": 0.5}))
    with pytest.raises(SystemExit) as exit_info:
        main([str(a), "--against", str(tmp_path / "bare.json")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "per-episode" in err and len(err.splitlines()) == 1


def test_a_programs_evaluation_compares_start_by_start_with_a_policys(tmp_path):
    program = tmp_path / "program.json"  # train.leap_search --evaluate: the outcomes by start
    by_start = {
        "gap_start": [2.0, 2.01, 2.02], "success": [True, False, True], "touched_hurdle": [True, False, False]
    }
    program.write_text(json.dumps({"success_rate": 2 / 3, "by_start": by_start}))
    policy = _eval(tmp_path / "policy.json", ["success", "success", "fell_over"])
    out = compare([(program, policy)])
    assert out["a_rate"] == pytest.approx(2 / 3) and (out["only_a"], out["only_b"]) == (1, 1)
    clean = compare([(program, policy)], metric="clean_success")
    assert clean["a_rate"] == pytest.approx(1 / 3)
    shifted = tmp_path / "shifted.json"
    shifted.write_text(json.dumps({"by_start": {**by_start, "gap_start": [2.0, 2.5, 3.0]}}))
    with pytest.raises(UserError, match="not evaluated on the same episodes"):
        compare([(program, shifted)])
