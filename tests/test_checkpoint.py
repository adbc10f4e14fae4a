"""Checkpoint files (``train/checkpoint.py``): plain data only, per-member saves, and the code
revision a stage file records (``train/provenance.py``)."""

import builtins
import hashlib
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from train import checkpoint, provenance
from train import eval as evaluation

SHIPPED = Path(__file__).resolve().parents[1] / "results" / "gap_cpu" / "stage_3"


def error_line(capsys) -> str:
    """The one ``error:`` line on stderr."""
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip() and "%|" not in line]
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


class Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return builtins.exec, (f"open({self.marker!r}, 'w').write('ran')",)


def test_crafted_checkpoint_is_refused_without_running_it(tmp_path, capsys):
    marker = tmp_path / "payload_ran"
    path = tmp_path / "best.pt"
    torch.save({"algo": "ppo", "stage": "1", "task": "gap", "policy": Payload(marker)}, path)
    with pytest.raises(SystemExit) as exc:
        evaluation.main(["--checkpoint", str(path), "--episodes", "1"])
    assert exc.value.code == 2
    assert "not plain data" in error_line(capsys)
    assert not marker.exists()


def test_numpy_values_are_saved_as_plain_data(tmp_path):
    path = tmp_path / "x.pt"
    checkpoint.save({"mentors": np.ones((2, 5), np.float32), "n": np.int64(3)}, path)
    loaded = torch.load(path, weights_only=True)
    assert torch.equal(loaded["mentors"], torch.ones(2, 5)) and loaded["n"] == 3


def _member_first_state(population: int, offset: float = 0.0) -> dict:
    return {
        "trainer": {"w": torch.arange(population * 6.0).reshape(population, 2, 3) + offset,
                    "moments": [torch.ones(population, 4) * offset], "steps": 7},
        "iteration": 3,
    }


def test_a_state_saved_per_member_loads_whole_and_keeps_only_its_own_files(tmp_path):
    path = tmp_path / "last.pt"
    checkpoint.save(_member_first_state(3), path, per_member="trainer", population=3)
    first = sorted(p.name for p in tmp_path.iterdir())
    assert len(first) == 4 and "last.pt" in first  # the main file and one file per member
    checkpoint.save(_member_first_state(3, offset=1.0), path, per_member="trainer", population=3)
    second = sorted(p.name for p in tmp_path.iterdir())
    assert len(second) == 4 and set(first) & set(second) == {"last.pt"}  # the first save's members are gone
    loaded = checkpoint.load(path)
    expected = _member_first_state(3, offset=1.0)
    assert torch.equal(loaded["trainer"]["w"], expected["trainer"]["w"])
    assert torch.equal(loaded["trainer"]["moments"][0], expected["trainer"]["moments"][0])
    assert loaded["trainer"]["steps"] == 7 and loaded["iteration"] == 3
    assert "trainer" not in torch.load(path, weights_only=True)  # the main file holds no member's data
    with pytest.raises(ValueError, match="not member-first for 2 members"):
        checkpoint.save(_member_first_state(3), path, per_member="trainer", population=2)


def test_a_crash_while_saving_per_member_leaves_the_previous_save_whole(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    checkpoint.save(_member_first_state(2), path, per_member="trainer", population=2)
    real_save = torch.save
    def crash_on_second_member(obj, f):
        if isinstance(obj, dict) and obj.get("member") == 1:
            raise KeyboardInterrupt
        real_save(obj, f)

    monkeypatch.setattr(torch, "save", crash_on_second_member)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.save(_member_first_state(2, offset=5.0), path, per_member="trainer", population=2)
    monkeypatch.setattr(torch, "save", real_save)
    loaded = checkpoint.load(path)
    assert torch.equal(loaded["trainer"]["w"], _member_first_state(2)["trainer"]["w"])


def test_missing_or_foreign_member_files_are_refused(tmp_path):
    path = tmp_path / "last.pt"
    checkpoint.save(_member_first_state(2), path, per_member="trainer", population=2)
    members = sorted(tmp_path.glob("last.*.member*.pt"))
    other = tmp_path / "other"
    checkpoint.save(_member_first_state(2), other / "last.pt", per_member="trainer", population=2)
    foreign = sorted(other.glob("last.*.member*.pt"))[1]
    members[1].write_bytes(foreign.read_bytes())  # a member file of another save, under this save's name
    with pytest.raises(checkpoint.CheckpointError, match="belongs to another save"):
        checkpoint.load(path)
    members[1].unlink()
    with pytest.raises(checkpoint.CheckpointError, match=f"needs its member file {members[1].name}"):
        checkpoint.load(path)
    state = torch.load(path, weights_only=True)
    state["member_files"]["names"][0] = "../elsewhere.pt"
    torch.save(state, path)
    with pytest.raises(checkpoint.CheckpointError, match="outside its directory"):
        checkpoint.load(path)


# the code revision --------------------------------------------------------------------------------
def git(directory, *args) -> str:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    return subprocess.run(["git", "-C", str(directory), "-c", "user.name=t", "-c", "user.email=t@t",
                           "-c", "commit.gpgsign=false", *args],
                          check=True, capture_output=True, text=True, env=env).stdout


def test_code_revision_outside_a_git_checkout_is_unknown(tmp_path, monkeypatch):
    unknown = {"commit": None, "dirty": None, "diff_sha256": None}
    assert provenance.code_revision(tmp_path) == unknown
    assert provenance.code_revision(tmp_path / "absent") == unknown
    monkeypatch.setenv("PATH", str(tmp_path))  # no git at all
    assert provenance.code_revision() == unknown


def test_code_revision_names_the_commit_and_hashes_the_diff(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    git(repo, "init", "-q")
    (repo / "a.py").write_text("x = 1\n")
    git(repo, "add", "a.py")
    git(repo, "commit", "-q", "-m", "first")
    head = git(repo, "rev-parse", "HEAD").strip()
    assert provenance.code_revision(repo) == {"commit": head, "dirty": False, "diff_sha256": None}
    (repo / "a.py").write_text("x = 2\n")
    unstaged = provenance.code_revision(repo)
    diff = subprocess.run(["git", "-C", str(repo), "diff", "HEAD", "--binary"], capture_output=True).stdout
    assert unstaged == {"commit": head, "dirty": True, "diff_sha256": hashlib.sha256(diff).hexdigest()}
    git(repo, "add", "a.py")
    assert provenance.code_revision(repo) == unstaged  # a staged change is the same difference
    (repo / "untracked").mkdir()
    (repo / "untracked" / "b.py").write_text("")
    assert provenance.code_revision(repo / "untracked")["commit"] is None  # git tracks nothing there


def test_stage_files_of_older_versions_record_no_code(tmp_path):
    path = SHIPPED / "best.pt"
    assert checkpoint.recorded_code(path) is None  # and they load as before (tests/test_results.py)
    assert provenance.describe(checkpoint.recorded_code(path)) == "unknown (not recorded)"
    revision = {"commit": "0" * 40, "dirty": True, "diff_sha256": "ab" * 32}
    checkpoint.save({"policy": {}, "code": revision}, tmp_path / "best.pt")
    assert checkpoint.recorded_code(tmp_path / "best.pt") == revision
    assert provenance.describe(revision) == f"{'0' * 40} with uncommitted changes (diff sha256 {'ab' * 6})"
    checkpoint.save({"policy": {}}, tmp_path / "last.pt")  # a file without it: config.json's
    (tmp_path / "config.json").write_text(json.dumps({"args": {}, "code": {**revision, "dirty": False}}))
    assert checkpoint.recorded_code(tmp_path / "last.pt")["dirty"] is False
    assert provenance.describe(provenance.unknown_revision()) == "unknown (not in a git checkout)"
