"""The searches' algorithms as saved state, and searches that stop and resume where they were."""

import csv
import fcntl
import json
import math
from pathlib import Path

import numpy as np
import pytest

from agile_newton.errors import OptionError
from agile_newton.search.algorithm import algorithm_from_state, make_algorithm
from train import gait_search, leap_search, search_state
from train.search_state import STATE_FILE

LEAP = [
    "--seconds", "0.3", "--family.trigger-distance", "1.9", "1.9", "--gap-starts", "2.0",
    "--gap-sizes", "0.5", "--population", "2", "--starts", "2", "--generations", "3",
    "--final-candidates", "2", "--gap-start-range", "2.0", "2.4",
]  # fmt: skip
GAIT = ["--population", "4", "--starts", "2", "--generations", "3", "--seconds", "0.2"]
GAIT += ["--final-candidates", "2"]


def _sphere(programs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return -((programs - 0.3) ** 2).sum(1) + 0.01 * rng.standard_normal(len(programs))


@pytest.mark.parametrize("name", ["cem", "cma"])
def test_an_algorithm_rebuilt_from_its_state_goes_on_as_it_would_have(name):
    def make():
        return make_algorithm(
            name, np.zeros(5), 0.5, population=8, elite_count=2, min_std=0.03,
            searched=[True, True, False, True, True], rng=np.random.default_rng(0), first=np.zeros(5),
            rngs={"other": np.random.default_rng(1)},
        )  # fmt: skip

    def generations(algorithm, count):
        out = []
        for _ in range(count):
            programs = algorithm.ask()
            algorithm.tell(programs, _sphere(programs, algorithm.rng))
            other = algorithm.rngs["other"].random()
            algorithm.rows.append({"generation": algorithm.generation, "other": other})
            out.append(programs)
        return out

    whole = make()
    straight = generations(whole, 6)
    stopped = make()
    first = generations(stopped, 3)
    state = json.loads(json.dumps(stopped.state_dict()))  # plain data: through JSON and back
    resumed = algorithm_from_state(state)
    assert resumed.generation == 3 and len(resumed.rows) == 3
    rest = generations(resumed, 3)
    for a, b in zip(straight, first + rest, strict=True):
        np.testing.assert_array_equal(a, b)
    assert json.dumps(whole.state_dict()) == json.dumps(resumed.state_dict())
    assert np.all(np.concatenate(straight)[:, 2] == 0.0)  # the number not searched stays at the centre
    assert whole.archive.best()[2] == 0.0 and whole.std[2] == 0.0 and np.all(whole.std[[0, 1, 3, 4]] > 0)
    assert np.abs(whole.archive.best() - 0.3)[[0, 1, 3, 4]].max() < 0.3  # it learns


def test_a_malformed_state_is_refused():
    with pytest.raises(ValueError, match="not the state of a search algorithm"):
        algorithm_from_state({"algorithm": "annealing"})
    state = make_algorithm(
        "cma", np.zeros(3), 0.5, population=4, elite_count=2, min_std=0.0, rng=np.random.default_rng(0)
    ).state_dict()
    state["state"]["mean"] = [1.0, 2.0, 3.0]  # not where its fitness history leads
    with pytest.raises(ValueError, match="does not replay"):
        algorithm_from_state(state)


def _messages(captured) -> list[str]:
    """The lines of stderr but the progress bar's."""
    lines = captured.err.replace("\r", "\n").splitlines()
    return [line for line in lines if line.strip() and not line.startswith("leap search")]


def _rows(path) -> list[dict]:
    with path.open(newline="") as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def _result(path) -> str:
    """A result file but its wall time and output directory, as JSON (in which NaN equals NaN)."""
    result = {k: v for k, v in json.loads(path.read_text()).items() if k != "wall_s"}
    result["search"] = {k: v for k, v in result["search"].items() if k != "out"}
    return json.dumps(result, sort_keys=True)


def _stop_after(generation: int):
    def stop(algorithm):
        if algorithm.generation == generation + 1:
            raise KeyboardInterrupt

    return stop


@pytest.mark.slow
@pytest.mark.parametrize(
    "tool, argv",
    [
        (leap_search, LEAP),
        (leap_search, [*LEAP, "--mentor-checkpoint", "--mentor.groups", "2", "--mentor.interval", "1"]),
        (gait_search, GAIT),
        (gait_search, [*GAIT, "--algorithm", "cma"]),
    ],
    ids=["leap", "leap-mentor", "gait", "gait-cma"],
)
def test_a_search_stopped_after_a_generation_resumes_to_the_result_of_one_never_stopped(
    tool, argv, tmp_path, capsys
):
    whole, parted = tmp_path / "whole", tmp_path / "parted"
    tool.main([*argv, "--out", str(whole)])
    capsys.readouterr()
    with pytest.raises(SystemExit) as stopped:  # Ctrl-C after generation 1
        tool.main([*argv, "--out", str(parted)], on_generation=_stop_after(1))
    assert stopped.value.code == 130
    err = _messages(capsys.readouterr())
    assert len(err) == 1 and err[0].startswith("interrupted; resume with: python -m train.")
    assert err[0].endswith("--resume")
    state = json.loads((parted / STATE_FILE).read_text())
    assert state["algorithm"]["generation"] == 2 and not state["finished"]
    assert len(_rows(parted / "generations.csv")) == 2 and not (parted / "best.json").exists()

    with pytest.raises(SystemExit) as refused:  # the directory holds a search: not without --resume
        tool.main([*argv, "--out", str(parted)])
    err = _messages(capsys.readouterr())
    assert refused.value.code == 2 and len(err) == 1 and "--resume" in err[0] and err[0].startswith("error:")
    with pytest.raises(SystemExit) as differs:
        tool.main([*argv, "--seed", "1", "--out", str(parted), "--resume"])
    err = _messages(capsys.readouterr())
    assert differs.value.code == 2 and len(err) == 1 and "--seed" in err[0]

    del state["options"]["device"]  # as an older version saved it: an option added since is at its default
    (parted / STATE_FILE).write_text(json.dumps(state))
    tool.main([*argv, "--out", str(parted), "--resume"])
    assert "gen   2" in capsys.readouterr().out
    assert _rows(parted / "generations.csv") == _rows(whole / "generations.csv")
    assert _result(parted / "best.json") == _result(whole / "best.json")
    assert json.loads((parted / STATE_FILE).read_text())["finished"]

    report = tmp_path / "again.json"  # a finished search: its result, nothing run
    tool.main([*argv, "--out", str(parted), "--resume", "--json", str(report)])
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "finished" in out[0]
    assert json.loads(report.read_text()) == json.loads((parted / "best.json").read_text())


def test_an_option_a_saved_search_lacks_counts_as_its_default():
    defaults = {"seed": 0, "added": False}
    search_state._check_options(Path("s.json"), {"seed": 3}, {"seed": 3, "added": False}, defaults)
    with pytest.raises(OptionError, match="--added True"):
        search_state._check_options(Path("s.json"), {"seed": 3}, {"seed": 3, "added": True}, defaults)
    # in a nested option (a field added to the program family): its default where the state lacks it
    nested = {"family": {"knots": 5, "added": False}}
    search_state._check_options(Path("s.json"), {"family": {"knots": 5}}, nested, nested)
    with pytest.raises(OptionError, match="--family"):
        on = {"family": {"knots": 5, "added": True}}
        search_state._check_options(Path("s.json"), {"family": {"knots": 5}}, on, nested)


def test_a_second_writer_of_an_output_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "leap"
    out.mkdir()
    with (out / ".lock").open("w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(SystemExit) as refused:
            leap_search.main([*LEAP, "--out", str(out)])
    err = _messages(capsys.readouterr())
    assert refused.value.code == 2 and len(err) == 1 and "is in use by" in err[0]


@pytest.mark.parametrize("where", ["theta", "gait", "height"])
def test_a_program_file_with_a_number_that_is_not_finite_is_one_error_line(where, tmp_path, capsys):
    from agile_newton.leap_program import LeapFamily

    family = LeapFamily(knot_count=1)
    data = {
        "pmtg": {"leg_offsets": [0, 0, 0.5, 0.5], "gait": [0.1] * 15, "height": [-0.4, 0.2]},
        "leap": {"family": {"knot_count": 1}, "theta": [0.0] * family.dim},
    }
    target = {"theta": data["leap"]["theta"], "gait": data["pmtg"]["gait"], "height": data["pmtg"]["height"]}
    target[where][0] = math.nan if where != "height" else -math.inf
    path = tmp_path / "program.json"
    path.write_text(json.dumps(data))
    tools = [leap_search] if where == "theta" else [leap_search, gait_search]
    for tool in tools:
        with pytest.raises(SystemExit) as refused:
            tool.main(["--evaluate", str(path)])
        err = _messages(capsys.readouterr())
        assert refused.value.code == 2 and len(err) == 1, err
        assert err[0].startswith("error:") and "not finite" in err[0] and where in err[0]
