"""``tcstereo bench`` faults: a --weights file no method can load, and a bench stopped midway."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import tcstereo_cli.bench as bench
from tcstereo_cli import perf
from tcstereo_cli.bench import BenchConfig, run_bench
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import CheckpointError, OutputError

needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")


# ----------------------------------------------------------------------------- weights refused up front

@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A loadable checkpoint of the narrow test network (our format)."""
    import torch

    from test_bench import TINY
    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import save_checkpoint

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("weights") / "tiny.pt"
    save_checkpoint(path, TCStereo(ModelConfig(**TINY)), "tiny")
    return path


def _bad_weights(kind: str, folder: Path, good: Path) -> Path:
    """A --weights file of ``kind`` in ``folder`` (``good``: a loadable checkpoint to spoil)."""
    path = folder / f"{kind}.pt"
    if kind == "corrupt":
        path.write_bytes(b"not a checkpoint")
    elif kind == "truncated":
        data = good.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "folder":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "other-preset":  # the narrow network's tensors alone: an official-format file of another model
        import torch

        from tcstereo_cli.model.weights import load_checkpoint

        torch.save(load_checkpoint(good)[0].state_dict(), path)
    return path


#: what the refusal says after ``--weights <file>: `` (the whole rest, or how it starts)
REFUSALS = {
    "corrupt": ("==", "not a PyTorch checkpoint (.pt / .pth)"),
    "truncated": ("startswith", "cannot read checkpoint (RuntimeError: PytorchStreamReader failed reading zip archive"),
    "folder": ("==", "is a folder, not a checkpoint file"),
    "fifo": ("==", "is a FIFO, not a checkpoint file"),
    "other-preset": ("startswith", "checkpoint does not fit the model (missing "),
}


@pytest.mark.parametrize("kind", list(REFUSALS))
def test_a_weights_file_no_method_can_load_is_refused_before_anything_is_generated(
        kind: str, tmp_path: Path, tiny_checkpoint: Path, make_sequence) -> None:  # noqa: ANN001
    """Such a file was only found at the method that loads it: the sequences were generated, the
    other methods run, and the bench ended with a 'skipped' row (exit 0)."""
    if kind == "fifo" and not hasattr(os, "mkfifo"):
        pytest.skip("needs os.mkfifo")
    weights = _bad_weights(kind, tmp_path, tiny_checkpoint)
    seq = make_sequence(tmp_path / "seq", n_frames=2)
    out = tmp_path / "out"
    config = BenchConfig(out_dir=out, methods=("tcstereo-single", "sgbm"), synth=("easy",), data=(seq.root,),
                         frames=2, size=(64, 48), weights=weights, device="cpu")
    with pytest.raises(CheckpointError) as err:
        run_bench(config)
    message = str(err.value)
    how, rest = REFUSALS[kind]
    assert message.startswith(f"--weights {weights}: ") and "\n" not in message, message
    tail = message[len(f"--weights {weights}: "):]
    assert tail == rest if how == "==" else tail.startswith(rest), message
    assert not out.exists()  # no sequence generated, no method run, nothing written


@needs_fifo
def test_the_cli_refuses_bad_weights_in_one_line_and_writes_nothing(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """The CLI said so in a table row and exited 0 (another method ran) with results.json written."""
    fifo, garbage = tmp_path / "w.pt", tmp_path / "garbage.pt"
    os.mkfifo(fifo)
    garbage.write_bytes(b"not a checkpoint")
    base = ["bench", "--no-synth", "--data", str(stereo_sequence.root), "--frames", "2", "-q", "--device", "cpu"]
    cases = {
        ("--methods", "tcstereo-single,sgbm", "--weights", str(fifo)): f"--weights {fifo}: is a FIFO, not a checkpoint file",
        ("--methods", "tcstereo,sgbm", "--weights", str(garbage)):
            f"--weights {garbage}: not a PyTorch checkpoint (.pt / .pth)",
        ("--methods", "raft-n5,sgbm", "--raft-weights", str(garbage)):
            f"--raft-weights {garbage}: not a PyTorch checkpoint (.pt / .pth)",
    }
    for extra, line in cases.items():
        out = tmp_path / "out"
        res = CliRunner().invoke(cli, [*base, *extra, "-o", str(out)])
        assert (res.exit_code, res.output) == (1, f"Error: {line}\n"), (extra, res.output)
        assert not out.exists()


# ----------------------------------------------------------------------------- a bench stopped midway

def _stop_in(sequence: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Make the run of a method on ``sequence`` stop (Ctrl-C) once its child has written frame 0."""
    real = perf.run_measured

    def stopped(cmd, **kwargs):  # noqa: ANN001, ANN003, ANN202
        run_dir = Path(cmd[-1]).parent  # the job file's folder
        if run_dir.parent.name == sequence:
            (run_dir / "disp").mkdir()
            np.save(run_dir / "disp" / "000000.npy", np.zeros((48, 64), np.float32))
            (run_dir / "run.json").write_text('{"tool": "tcstereo run", "complete": false}')
            raise KeyboardInterrupt
        return real(cmd, **kwargs)

    monkeypatch.setattr(perf, "run_measured", stopped)


def _pending(out: Path) -> list[str]:
    """The run folders the record of a bench that has not written its results lists."""
    return [r["run_dir"] for r in json.loads((out / bench.PENDING_RECORD).read_text())["results"]]


def test_a_bench_stopped_in_a_method_leaves_no_half_run_and_the_next_clears_what_it_left(
        tmp_path: Path, make_sequence, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """Ctrl-C in the second run of a fresh bench left runs/b/sgbm holding one frame of two, and
    runs/a/sgbm, which no results list: a rerun on b alone kept that one for good."""
    a, b = make_sequence(tmp_path / "a").root, make_sequence(tmp_path / "b").root
    out = tmp_path / "out"
    config = BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(a, b), frames=2)
    _stop_in("b", monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        run_bench(config)
    assert not (out / "runs" / "b").exists()  # the half-written run is gone
    job = json.loads((out / "runs" / "a" / "sgbm" / "bench_job.json").read_text())
    assert job["parent_pid"] == os.getpid()  # the worker dies with the bench
    assert not (out / "results.json").exists() and not (out / "results.md").exists()
    assert _pending(out) == ["runs/a/sgbm", "runs/b/sgbm"]
    monkeypatch.undo()
    (row,) = run_bench(BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(b,), frames=2)).rows
    assert row["status"] == "ok" and row["sequence"] == "b"
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["b"]  # a's run was never a result
    assert sorted(p.name for p in (out / "runs" / "b" / "sgbm" / "disp").iterdir()) == ["000000.npy", "000001.npy"]
    assert not (out / bench.PENDING_RECORD).exists()


_KILLED_BENCH = """
import os, signal, sys
from pathlib import Path
import tcstereo_cli.perf as perf
from tcstereo_cli.bench import BenchConfig, run_bench
real = perf.run_measured
def killed(cmd, **kwargs):
    run_dir = Path(cmd[-1]).parent
    if run_dir.parent.name == "b":  # the child has written half a frame; the bench is killed outright
        (run_dir / "disp").mkdir()
        (run_dir / "disp" / "000000.npy").write_bytes(b"half")
        os.kill(os.getpid(), signal.SIGKILL)
    return real(cmd, **kwargs)
perf.run_measured = killed
out, a, b = map(Path, sys.argv[1:])
run_bench(BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(a, b), frames=2))
"""


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_the_bench_after_a_killed_one_redoes_or_removes_what_it_left(tmp_path: Path, make_sequence) -> None:  # noqa: ANN001
    """A rerun killed outright withdrew the earlier results.json, and with it the only list of the
    run folders: the next bench, on b alone, kept the earlier a run that no results list."""
    a, b = make_sequence(tmp_path / "a").root, make_sequence(tmp_path / "b").root
    out = tmp_path / "out"
    run_bench(BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(a, b), frames=2))
    killed = subprocess.run([sys.executable, "-c", _KILLED_BENCH, str(out), str(a), str(b)], capture_output=True,
                            text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert (out / "runs" / "b" / "sgbm" / "disp" / "000000.npy").read_bytes() == b"half"
    assert not (out / "results.json").exists()
    assert _pending(out) == ["runs/a/sgbm", "runs/b/sgbm"]
    (row,) = run_bench(BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(b,), frames=2)).rows
    assert row["status"] == "ok"
    assert [r["run_dir"] for r in json.loads((out / "results.json").read_text())["results"]] == \
        [str(out / "runs" / "b" / "sgbm")]
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["b"]
    assert np.load(out / "runs" / "b" / "sgbm" / "disp" / "000000.npy").shape == (48, 64)  # redone, not the half
    assert not (out / bench.PENDING_RECORD).exists()


def test_a_run_folder_bench_did_not_write_is_refused_not_deleted(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """A folder of the user's at OUT/runs/<sequence>/<method> was deleted and run into. (In a folder
    a bench wrote: one without a bench's record is refused as a whole, bench.check_out_dir.)"""
    out = tmp_path / "out"
    mine = out / "runs" / "seq" / "sgbm"
    mine.mkdir(parents=True)
    (mine / "notes.txt").write_text("mine")
    (out / bench.PENDING_RECORD).write_text(json.dumps(bench._pending_record(set())))  # a bench's folder
    config = BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(stereo_sequence.root,), frames=2)
    with pytest.raises(OutputError) as err:
        run_bench(config)
    assert str(err.value) == (f"{mine}: holds files tcstereo bench did not write (no bench_job.json); move them, "
                              "or choose another -o")
    assert (mine / "notes.txt").read_text() == "mine" and not (out / "results.json").exists()
    (mine / "notes.txt").unlink()  # an empty folder there is bench's to use
    (row,) = run_bench(config).rows
    assert row["status"] == "ok" and (mine / "bench_job.json").is_file()


def test_the_cli_says_a_stopped_bench_left_no_results(tmp_path: Path, stereo_sequence,  # noqa: ANN001
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C said only 'interrupted', though the earlier results.json was gone."""
    _stop_in("seq", monkeypatch)
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["bench", "--no-synth", "--data", str(stereo_sequence.root), "--methods", "sgbm",
                                   "--frames", "2", "-q", "-o", str(out)])
    assert res.exit_code == 130, res.output
    assert res.output == (f"{out} holds no results of this bench (results.json is written once every method has "
                          "run); the same command runs it again and redoes or removes the run folders it left\n"
                          "interrupted\n")
    assert not (out / "runs").exists()


_PARENT = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import os, time; from tcstereo_cli.bench import _die_with_parent; "
                          "_die_with_parent(os.getppid()); print(os.getpid(), flush=True); time.sleep(60)"])
time.sleep(60)
"""


def _gone(pid: int) -> bool:
    """Whether process ``pid`` has ended (a zombie no one reaped counts as ended)."""
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0] == "Z"
    except (OSError, IndexError):
        return True


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG) is Linux's")
def test_a_worker_dies_with_a_bench_killed_outright() -> None:
    """A bench killed with SIGKILL left its worker running, writing on into a run folder the next
    bench redoes or removes."""
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True)
    line = parent.stdout.readline() if parent.stdout else ""
    parent.kill()
    parent.wait(10)
    assert line.strip().isdigit(), line
    worker = int(line)
    deadline = time.monotonic() + 10
    while not _gone(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    gone = _gone(worker)
    if not gone:
        os.kill(worker, signal.SIGKILL)  # the orphan this test made
    assert gone


def test_a_folder_holding_only_hidden_files_is_taken_as_empty(tmp_path):
    """``.DS_Store`` alone made bench refuse the folder as one holding files it did not write."""
    from tcstereo_cli.bench import check_out_dir

    (tmp_path / ".DS_Store").write_bytes(b"")
    check_out_dir(tmp_path)  # no refusal
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="holds notes.txt, which tcstereo bench did not write"):
        check_out_dir(tmp_path)
