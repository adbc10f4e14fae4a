"""Long runs that survive their faults: one writer per run directory, a full disk, a lost worker."""

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch
from short_task import short_task

from train import checkpoint, pipeline, run_lock, stage, stage_options
from train.plot import read_metrics

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--stage", "1", "--num-envs", "4", "--population", "2", "--ppo.num-steps-per-env", "4",
        "--ppo.num-learning-epochs", "1", "--ppo.num-mini-batches", "1", "--eval-envs-per-member", "1"]



def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("error:")]


def _iterations_once(stage_dir: Path, iterations: int, members: int = 2) -> bool:
    c = read_metrics(stage_dir / "metrics.csv").columns
    return sorted(c["iteration"].tolist()) == sorted(list(range(iterations + 1)) * members)


@pytest.fixture
def holder(tmp_path):
    """Start a process that holds a lock of ``tmp_path/run`` (``"stage"`` or ``"run"``); yields its pid."""
    procs = []

    def start(kind: str) -> int:
        code = textwrap.dedent(f"""
            import sys, time
            from train import run_lock
            hold = run_lock.hold_stage({str(tmp_path / "run")!r}, "1") if {kind!r} == "stage" \\
                else run_lock.hold_run({str(tmp_path / "run")!r})
            with hold:
                print("held", flush=True)
                time.sleep(120)
        """)
        proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
        procs.append(proc)
        assert proc.stdout.readline().strip() == "held"
        return proc.pid

    yield start
    for proc in procs:
        proc.kill()
        proc.wait()


def test_a_second_writer_of_a_stage_is_one_error_line_naming_the_holder(holder, tmp_path, capsys):
    pid = holder("stage")
    (tmp_path / "run" / "stage_1" / "last.pt").write_bytes(b"the running stage's file")
    with pytest.raises(SystemExit) as exc:
        stage.main([*TINY, "--iterations", "2", "--run-dir", str(tmp_path / "run"), "--resume"])
    assert exc.value.code == 2
    errors = _error_lines(capsys.readouterr().err)
    assert len(errors) == 1 and f"process {pid}" in errors[0] and "stage_1" in errors[0], errors
    assert (tmp_path / "run" / "stage_1" / "last.pt").read_bytes() == b"the running stage's file"
    with pytest.raises(SystemExit) as exc:  # a pipeline needs the whole run directory
        pipeline.main(["smoke", "--run-dir", str(tmp_path / "run"), "--resume"])
    assert exc.value.code == 2
    errors = _error_lines(capsys.readouterr().err)
    assert len(errors) == 1 and f"process {pid} (stage_1)" in errors[0], errors


def test_a_stage_beside_a_running_pipeline_is_refused(holder, tmp_path, capsys):
    pid = holder("run")
    with pytest.raises(SystemExit) as exc:
        stage.main([*TINY, "--stage", "baseline", "--iterations", "1", "--run-dir", str(tmp_path / "run")])
    assert exc.value.code == 2
    errors = _error_lines(capsys.readouterr().err)
    assert len(errors) == 1 and f"process {pid} (a pipeline)" in errors[0], errors
    assert not (tmp_path / "run" / "stage_baseline").exists()


def test_a_killed_holder_leaves_no_stale_lock(holder, tmp_path):
    pid = holder("stage")
    with pytest.raises(run_lock.RunLockedError):
        with run_lock.hold_stage(tmp_path / "run", "1"):
            pass
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    with run_lock.hold_stage(tmp_path / "run", "1"):
        pass


def test_locks_this_process_holds_nest_and_other_stages_share_the_run(tmp_path):
    with run_lock.hold_run(tmp_path), run_lock.hold_stage(tmp_path, "1"), run_lock.hold_stage(tmp_path, "2"):
        pass  # the pipeline's stages
    with run_lock.hold_stage(tmp_path, "1"), run_lock.hold_stage(tmp_path, "baseline"):
        with pytest.raises(run_lock.RunLockedError):  # not exclusive: the run is shared
            with run_lock.hold_run(tmp_path):
                pass


@pytest.mark.slow
def test_resuming_a_running_stage_is_refused_and_the_first_run_goes_on_as_if_alone(tmp_path):
    run_dir = tmp_path / "run"
    # far more iterations than the test waits for: the first run is still going when the second
    # starts however fast the machine is, and is stopped with Ctrl-C after the refusal
    argv = [*TINY, "--iterations", "100000", "--run-dir", str(run_dir)]
    log = (tmp_path / "first.log").open("w")
    first = subprocess.Popen([sys.executable, "-m", "train.stage", *argv], cwd=ROOT, stdout=log, stderr=log)
    try:
        deadline = time.monotonic() + 240
        while not (run_dir / "stage_1" / "last.pt").exists():
            assert first.poll() is None and time.monotonic() < deadline, "the first run did not save"
            time.sleep(0.2)
        # about 10 s on a quiet machine, almost all of it imports; minutes on a loaded one
        second = subprocess.run([sys.executable, "-m", "train.stage", *argv, "--resume"], cwd=ROOT,
                                capture_output=True, text=True, timeout=300)
        errors = _error_lines(second.stderr)
        assert second.returncode == 2 and len(errors) == 1, second.stderr
        assert f"process {first.pid}" in errors[0]
        assert first.poll() is None, "the first run ended before the refusal was tested"
        first.send_signal(signal.SIGINT)
        first.wait(timeout=300)
    finally:
        first.kill()
        log.close()
    text = (tmp_path / "first.log").read_text()
    assert first.returncode == 130 and "interrupted; resume with:" in text, text
    iterations = read_metrics(run_dir / "stage_1" / "metrics.csv").columns["iteration"].tolist()
    last = int(max(iterations))  # every iteration the first run logged, once, by it alone
    assert last >= 1 and sorted(iterations) == sorted(list(range(last + 1)) * 2)
    assert checkpoint.recorded_code(run_dir / "stage_1" / "last.pt") is not None


class FullDisk:
    """``torch.save`` in :mod:`train.checkpoint`, failing as a full disk does from its ``fail_at``-th call."""

    def __init__(self, monkeypatch, fail_at: int):
        self.calls = 0
        original = checkpoint.torch.save

        def save(obj, f, *args, **kwargs):
            self.calls += 1
            if self.calls >= fail_at:
                f.write(b"part of a file")
                try:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                except OSError:  # as torch's zip writer reports it, on closing the file
                    raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos") from None
            return original(obj, f, *args, **kwargs)

        monkeypatch.setattr(checkpoint.torch, "save", save)


def test_a_full_disk_is_one_error_line_and_the_last_complete_save_resumes(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    argv = [*TINY, "--iterations", "3", "--run-dir", str(tmp_path)]
    out = tmp_path / "stage_1"
    with monkeypatch.context() as mp:
        FullDisk(mp, fail_at=5)  # a save is 2 member files and last.pt: the second save's second member
        with pytest.raises(SystemExit) as exc:
            stage.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    errors = _error_lines(err)
    assert len(errors) == 1, err
    assert str(out) in errors[0] and "No space left on device" in errors[0] and "MB free" in errors[0]
    assert "keeps iteration 1" in errors[0]
    assert f"resume with: python -m train.stage {' '.join(argv)} --resume" in err
    saved = checkpoint.load(out / "last.pt")
    assert saved["iteration"] == 1
    files = sorted(p.name for p in out.iterdir())
    assert len([n for n in files if ".member" in n]) == 2 and not [n for n in files if n.endswith(".tmp")]
    stage.main([*argv, "--resume"])
    assert _iterations_once(out, 3)
    assert len(list(out.glob("last.*.member*.pt"))) == 2


def test_a_full_disk_at_the_first_save_says_nothing_was_saved(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(stage_options, "make_task", short_task)
    FullDisk(monkeypatch, fail_at=2)
    with pytest.raises(SystemExit) as exc:
        stage.main([*TINY, "--iterations", "2", "--run-dir", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(_error_lines(err)) == 1 and "nothing was saved" in err and "resume with" not in err
    assert not list((tmp_path / "stage_1").glob("*.pt")) and not list(tmp_path.rglob("*.tmp"))


def test_an_interrupt_during_a_save_comes_once_the_save_is_whole(tmp_path, monkeypatch):
    original = checkpoint.torch.save

    def save(obj, f, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)  # as a job scheduler's stop would, mid-save
        return original(obj, f, *args, **kwargs)

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint.torch, "save", save)
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        with pytest.raises(KeyboardInterrupt):
            checkpoint.save({"trainer": {"w": torch.zeros(2, 3)}, "iteration": 7}, tmp_path / "last.pt",
                            per_member="trainer", population=2)
    finally:
        signal.signal(signal.SIGTERM, previous)
    monkeypatch.undo()
    assert checkpoint.load(tmp_path / "last.pt")["iteration"] == 7
    assert not list(tmp_path.glob("*.tmp"))


def _worker_pids() -> list[int]:
    """Process ids of the Ray actors of this machine that run a MemberWorker."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            if b"ray::MemberWorker" in cmdline:
                pids.append(int(entry.name))
    return pids


@pytest.mark.slow
def test_a_lost_worker_is_one_error_line_and_the_run_resumes(tmp_path):
    argv = ["--stage", "1", "--num-envs", "4", "--population", "2", "--workers", "2", "--iterations", "20",
            "--ppo.num-steps-per-env", "4", "--ppo.num-learning-epochs", "1", "--ppo.num-mini-batches", "1",
            "--eval-envs-per-member", "1", "--run-dir", str(tmp_path)]
    run = subprocess.Popen([sys.executable, "-m", "train.stage", *argv], cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not (tmp_path / "stage_1" / "last.pt").exists():
            assert run.poll() is None and time.monotonic() < deadline, "the run did not save"
            time.sleep(0.2)
        pids = _worker_pids()
        assert len(pids) == 2, pids
        os.kill(pids[0], signal.SIGKILL)
        killed = time.monotonic()
        _, err = run.communicate(timeout=60)
        assert time.monotonic() - killed < 30
    finally:
        run.kill()
    errors = _error_lines(err)
    assert run.returncode == 2 and len(errors) == 1, err
    assert "died" in errors[0] and "member(s) [" in errors[0] and "keeps iteration" in errors[0], errors
    assert "Traceback" not in err
    assert f"resume with: python -m train.stage {' '.join(argv)} --resume" in err
    kept = checkpoint.load(tmp_path / "stage_1" / "last.pt")["iteration"]
    assert f"keeps iteration {kept}" in errors[0]
    resumed = subprocess.run([sys.executable, "-m", "train.stage", *argv, "--resume", "--workers", "1"],
                             cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr
    assert _iterations_once(tmp_path / "stage_1", 20)
