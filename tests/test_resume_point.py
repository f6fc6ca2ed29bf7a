"""``--resume`` of a temporal run (the network, ``--poses auto``) goes on from the resume point the run
saved (``OUT/.resume_state.pt``) instead of replaying every finished frame, and writes the files an
uninterrupted run writes; without a point that fits (damaged, of other settings, a frame before it lost)
it replays from the first frame as before. A saved network state is taken by another method object
only through ``load_state``, which checks the network it records."""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from tcstereo_cli import pipeline
from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.visual_odometry import OnlineTrajectory, PoseEstimate, TrajectoryMark
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.methods import sgbm
from tcstereo_cli.methods.tcstereo import TCStereoMethod, create
from tcstereo_cli.model.config import ModelConfig
from tcstereo_cli.model.predictor import Predictor, StreamState
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.model.weights import save_checkpoint
from tcstereo_cli.resume_point import (ResumePoint, ResumePointSaves, read_resume_point, record_sha256,
                                       save_resume_point)
from tcstereo_cli.run_folder import RESUME_POINT, RunJsonUpdates, claim_out_dir
from tcstereo_cli.pipeline import run_sequence
from test_method_tcstereo import TINY_CONFIG, _frames  # the tiny network, and frames for it
from test_pipeline import _twelve_bit_views  # 12-bit frames in 16-bit files, left frame 3 clipped
from test_run_lifecycle import _config, _tree  # the same run settings and folder listing

_STEPS = {"tcstereo": TCStereoMethod.step, "sgbm": sgbm.SGBMMethod.step}


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    """A checkpoint of ours of the tiny network (``TINY_CONFIG``), randomly initialised."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    save_checkpoint(path, TCStereo(ModelConfig(**TINY_CONFIG)), preset="tiny-test")
    return path


def _steps(monkeypatch, method: str = "tcstereo", stop_at: int | None = None) -> list[int]:
    """The method's step counts its calls (of every instance) into the list returned; with ``stop_at``,
    Ctrl-C arrives at that call (counted from 0), before the step."""
    real, calls = _STEPS[method], []

    def step(self, *args, **kwargs):
        if len(calls) == stop_at:
            raise KeyboardInterrupt
        calls.append(1)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(TCStereoMethod if method == "tcstereo" else sgbm.SGBMMethod, "step", step)
    return calls


def _net(weights: Path, iters: int = 1) -> dict[str, Any]:
    """Run settings of the tiny network, on the CPU in fp32 (deterministic)."""
    options = {"weights": weights, "iters": iters, "precision": "fp32", "device": "cpu", "net_scale": 1}
    return dict(method="tcstereo", max_disp=None, method_options=options)


def _records(out: Path) -> list[dict[str, Any]]:
    """run.json's per-frame records without their timing."""
    records = json.loads((out / "run.json").read_text())["per_frame"]
    return [{k: v for k, v in r.items() if k not in ("ms", "pose_ms")} for r in records]


def _same_run(out: Path, ref: Path) -> None:
    """``out`` holds the files and per-frame records of the uninterrupted run ``ref``, and no resume point."""
    assert not (out / RESUME_POINT).exists()
    assert _tree(out) == _tree(ref)
    assert _records(out) == _records(ref)


def _interrupted(config, monkeypatch, stop_at: int, method: str = "tcstereo") -> None:
    """Run ``config`` until Ctrl-C arrives at the method's ``stop_at``-th step."""
    _steps(monkeypatch, method, stop_at)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(config)


def _rewrite_run_json_every_frame(monkeypatch) -> None:
    """run.json rewritten after every frame, whatever the disk's speed (a point names a recorded frame)."""
    monkeypatch.setattr(pipeline, "RunJsonUpdates", functools.partial(RunJsonUpdates, min_interval_s=0.0,
                                                                      max_share=math.inf))


@pytest.fixture
def posed(make_sequence, tmp_path):
    """A 6-frame 64x48 sequence and its settings with its pose file (the network runs temporally)."""
    seq = make_sequence(tmp_path / "seq", n_frames=6)
    return seq, dict(trajectory=read_poses(seq.poses_tum), poses_path=seq.poses_tum, formats=("png", "npy"), depth=True)


# ---------------------------------------------------------------- exact, and without the replay


@pytest.mark.parametrize("stop_at", [1, 4])
def test_a_network_run_resumes_from_its_resume_point_with_the_files_of_an_uninterrupted_run(
        posed, tiny_weights, tmp_path, monkeypatch, stop_at):
    seq, kw = posed
    net = _net(tiny_weights)
    ref, out = tmp_path / "ref", tmp_path / "out"
    run_sequence(_config(seq, ref, **kw, **net))
    _interrupted(_config(seq, out, **kw, **net), monkeypatch, stop_at)
    point, why = read_resume_point(out / RESUME_POINT)
    assert why == "" and (point.frame, point.position) == (stop_at - 1, stop_at - 1)  # the last frame finished
    calls = _steps(monkeypatch)
    result = run_sequence(_config(seq, out, resume=True, **kw, **net))
    assert result.written == list(range(stop_at, 6))
    assert len(calls) == 6 - stop_at  # no frame replayed
    _same_run(out, ref)
    assert all(r["info"]["temporal"] for r in _records(out)[1:])  # the restored state was taken, and warped


@pytest.mark.parametrize(("method", "stop_at"), [("tcstereo", 2), ("tcstereo", 4), ("sgbm", 3)])
def test_an_auto_poses_run_resumes_from_its_resume_point_with_the_trajectory_of_an_uninterrupted_run(
        make_sequence, tiny_weights, tmp_path, monkeypatch, method, stop_at):
    """Ctrl-C lands in the method's step, after the frame's pose was chained onto the trajectory: the
    point holds the trajectory as it was after the frame before."""
    seq = make_sequence(tmp_path / "seq", n_frames=6, height=96, width=128, disparity=10)
    kw = dict(auto_poses=True, formats=("png", "npy"), **(_net(tiny_weights) if method == "tcstereo" else {}))
    ref, out = tmp_path / "ref", tmp_path / "out"
    run_sequence(_config(seq, ref, **kw))
    _interrupted(_config(seq, out, **kw), monkeypatch, stop_at, method)
    assert len(read_resume_point(out / RESUME_POINT)[0].online["trajectory"]["poses"]) == stop_at
    calls = _steps(monkeypatch, method)
    run_sequence(_config(seq, out, resume=True, **kw))
    assert len(calls) == 6 - stop_at
    _same_run(out, ref)  # the pose files too
    assert json.loads((out / "run.json").read_text())["poses"] == json.loads((ref / "run.json").read_text())["poses"]


def test_a_run_stopped_before_its_pose_files_writes_them_from_the_resume_point(stereo_sequence, tmp_path,
                                                                               monkeypatch):
    """Every frame done, the trajectory not yet written: the resume writes it without running a frame
    (it replayed them all)."""
    seq, kw = stereo_sequence, dict(auto_poses=True)
    ref, out = tmp_path / "ref", tmp_path / "out"
    run_sequence(_config(seq, ref, **kw))
    monkeypatch.setattr(OnlineTrajectory, "write", lambda self, *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, **kw))
    monkeypatch.undo()
    assert read_resume_point(out / RESUME_POINT)[0].frame == 3
    calls = _steps(monkeypatch, "sgbm")
    assert run_sequence(_config(seq, out, resume=True, **kw)).written == []
    assert calls == []
    _same_run(out, ref)


def test_a_run_killed_outright_resumes_from_the_point_it_saved_as_it_went(posed, tiny_weights, tmp_path,
                                                                         monkeypatch):
    """No Ctrl-C to save at: the folder as a SIGKILL after frame 2 leaves it (copied then) holds the
    point saved with the record's last rewrite."""
    seq, kw = posed
    net = _net(tiny_weights)
    ref, out, killed = tmp_path / "ref", tmp_path / "out", tmp_path / "killed"
    run_sequence(_config(seq, ref, **kw, **net))
    _rewrite_run_json_every_frame(monkeypatch)
    monkeypatch.setattr(pipeline, "ResumePointSaves", functools.partial(ResumePointSaves, min_interval_s=0.0,
                                                                        max_share=math.inf))

    def copy_at(phase: str, done: int, total: int) -> None:
        if phase == "frames" and done == 3:
            shutil.copytree(out, killed)

    run_sequence(_config(seq, out, **kw, **net), progress=copy_at)
    assert not (out / RESUME_POINT).exists()  # the run completed: nothing to resume
    assert read_resume_point(killed / RESUME_POINT)[0].frame == 2
    assert json.loads((killed / "run.json").read_text())["frames_done"] == [0, 1, 2]
    calls = _steps(monkeypatch)
    run_sequence(_config(seq, killed, resume=True, **kw, **net))
    assert len(calls) == 3
    _same_run(killed, ref)


def test_a_lost_frame_after_the_point_is_redone_from_it_and_one_before_it_replays_all(posed, tiny_weights,
                                                                                      tmp_path, monkeypatch):
    seq, kw = posed
    net = _net(tiny_weights)
    ref, out, early = tmp_path / "ref", tmp_path / "out", tmp_path / "early"
    run_sequence(_config(seq, ref, **kw, **net))
    # the record rewritten after every frame, the point saved after frame 0 only; killed after frame 3
    _rewrite_run_json_every_frame(monkeypatch)
    monkeypatch.setattr(ResumePointSaves, "due", lambda self: self.saved is None)

    def copy_at(phase: str, done: int, total: int) -> None:
        if phase == "frames" and done == 4:
            shutil.copytree(out, early)

    run_sequence(_config(seq, out, **kw, **net), progress=copy_at)
    monkeypatch.undo()
    assert read_resume_point(early / RESUME_POINT)[0].frame == 0
    (early / "disp" / "000002.npy").unlink()
    heard: list[str] = []
    calls = _steps(monkeypatch)
    assert run_sequence(_config(seq, early, resume=True, **kw, **net), warn=heard.append).written == [2, 4, 5]
    assert len(calls) == 5  # from the point after frame 0: 1 replayed, 2 redone, 3 replayed, 4 and 5
    _same_run(early, ref)
    assert heard == []
    # a frame before the point lost: the point cannot go on, the run replays from frame 0, saying nothing
    _interrupted(_config(seq, out, overwrite=True, **kw, **net), monkeypatch, 4)
    assert read_resume_point(out / RESUME_POINT)[0].frame == 3
    (out / "depth" / "000001.png").write_bytes(b"cut")
    calls = _steps(monkeypatch)
    assert run_sequence(_config(seq, out, resume=True, **kw, **net), warn=heard.append).written == [1, 4, 5]
    assert len(calls) == 6 and heard == []
    _same_run(out, ref)


# ---------------------------------------------------------------- a point that is not this run's


def _cut(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _of_version_99(path: Path) -> None:
    data = torch.load(path, weights_only=True)
    torch.save({**data, "version": 99}, path)


def _bit_flipped(path: Path) -> None:
    """One bit of the network state's disparity flipped where it lies in the file, which torch.load
    takes as it is (it checks no checksum of the tensors it reads)."""
    raw = bytearray(path.read_bytes())
    tensor = torch.load(path, weights_only=True)["method"]["stream"]["disp_q"]
    at = bytes(raw).find(tensor.numpy().tobytes())
    assert at > 0
    raw[at + 3] ^= 1
    path.write_bytes(bytes(raw))
    assert not torch.equal(torch.load(path, weights_only=True)["method"]["stream"]["disp_q"], tensor)


def replayed_after_spoiling(posed, weights: Path, ref: Path, out: Path, monkeypatch,
                            spoil: Callable[[Path], None]) -> str:
    """The one warning of a ``--resume`` whose point ``spoil`` changed: the run of ``posed`` with the
    tiny network is run whole into ``ref``, and into ``out`` stopped after frame 2, its point spoiled,
    then resumed, replaying frames 0-2 (checked)."""
    seq, kw = posed
    net = _net(weights)
    run_sequence(_config(seq, ref, **kw, **net))
    _interrupted(_config(seq, out, **kw, **net), monkeypatch, 3)
    spoil(out / RESUME_POINT)
    heard: list[str] = []
    calls = _steps(monkeypatch)
    run_sequence(_config(seq, out, resume=True, **kw, **net), warn=heard.append)
    assert len(calls) == 6  # frames 0-2 replayed
    said = [w for w in heard if "resume point" in w]
    assert len(said) == 1
    return said[0]


@pytest.mark.parametrize(("damage", "why"), [
    (_cut, "it cannot be read: cut short or damaged)"),
    (_of_version_99, "it is of format version 99; this tcstereo reads 2)"),
    (_bit_flipped, "its contents do not match the checksum it records: damaged)"),
])
def test_a_damaged_resume_point_is_said_and_the_run_replays_to_the_same_files(posed, tiny_weights, tmp_path,
                                                                              monkeypatch, damage, why):
    ref, out = tmp_path / "ref", tmp_path / "out"
    said = replayed_after_spoiling(posed, tiny_weights, ref, out, monkeypatch, damage)
    assert said.startswith(f"the resume point {out / RESUME_POINT} is not used ({why}")
    assert said.endswith("the finished frames are replayed from frame 0 to rebuild the state the run carries")
    assert not any("resume point" in w for w in json.loads((out / "run.json").read_text())["warnings"])
    _same_run(out, ref)


def test_a_resume_point_of_another_run_s_settings_is_not_used(posed, tiny_weights, tmp_path, monkeypatch):
    """A point of a run with --iters 1 copied into a run with --iters 2: its state, of the same shapes,
    would have been taken (its disparities are another network's)."""
    seq, kw = posed
    one, two = _net(tiny_weights, iters=1), _net(tiny_weights, iters=2)
    ref, a, b = tmp_path / "ref", tmp_path / "a", tmp_path / "b"
    run_sequence(_config(seq, ref, **kw, **two))
    _interrupted(_config(seq, a, **kw, **one), monkeypatch, 3)
    _interrupted(_config(seq, b, **kw, **two), monkeypatch, 3)
    shutil.copy(a / RESUME_POINT, b / RESUME_POINT)
    heard: list[str] = []
    calls = _steps(monkeypatch)
    run_sequence(_config(seq, b, resume=True, **kw, **two), warn=heard.append)
    assert len(calls) == 6
    assert [w for w in heard if "resume point" in w] == [
        f"the resume point {b / RESUME_POINT} is not used (it was saved by a run of other settings): the finished "
        "frames are replayed from frame 0 to rebuild the state the run carries"]
    _same_run(b, ref)


# ---------------------------------------------------------------- the folder knows the file


def test_overwrite_removes_the_resume_point_of_the_run_it_replaces(posed, tiny_weights, tmp_path, monkeypatch):
    seq, kw = posed
    net = _net(tiny_weights)
    out = tmp_path / "out"
    _interrupted(_config(seq, out, **kw, **net), monkeypatch, 2)
    assert out / RESUME_POINT in claim_out_dir(out, [], resume=False, overwrite=True)
    # replaced by a run that stops at its first frame: the folder, which the run did not make, is left empty
    _interrupted(_config(seq, out, overwrite=True, **kw, **net), monkeypatch, 0)
    assert list(out.iterdir()) == []


def test_the_save_is_due_every_interval_and_never_costing_more_than_its_share(tmp_path):
    saves = ResumePointSaves(tmp_path / RESUME_POINT, min_interval_s=10.0, max_share=0.02)
    assert not saves.due()  # the first one 10 s into the run
    saves.last -= 10.5
    assert saves.due()
    saves.cost = 0.5  # a save that took 0.5 s is due again 25 s after it, not 10 s
    assert not saves.due()
    saves.last -= 15.0
    assert saves.due()


def test_a_point_names_its_frame_and_fits_only_a_run_that_recorded_it_whole(tmp_path):
    point = ResumePoint(frame=4, position=2, settings_sha256="s", record_sha256="", method=None, online=None,
                        pose_check=None, dropped=None, png_peak=(3.5, 2))
    records = {0: {"index": 0}, 2: {"index": 2}, 4: {"index": 4, "ms": 12.0}}
    point = dataclasses.replace(point, record_sha256=record_sha256({"index": 4, "ms": 99.0}))  # timing left out
    assert point.fits([0, 2, 4, 6], records)
    assert not point.fits([0, 2, 4, 6], {k: v for k, v in records.items() if k != 2})  # frame 2 to redo
    assert not point.fits([0, 2, 4, 6], {**records, 4: {"index": 4, "info": {"k": 1}}})  # another record
    assert not point.fits([0, 4, 8], records)  # another frame at its position
    save_resume_point(tmp_path / RESUME_POINT, point)
    assert read_resume_point(tmp_path / RESUME_POINT) == (point, "")
    assert read_resume_point(tmp_path / "none.pt") == (None, "")


# ---------------------------------------------------------------- the network's id, bound through load_state


def test_a_saved_network_state_is_taken_by_another_method_object_only_through_load_state(tiny_weights):
    """Another method object (in another process alike) is another network: the state rebuilt from its
    dict is refused as before, and taken once ``load_state`` checked the network it records."""
    calib = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)
    frames = _frames(3)
    first = create(weights=tiny_weights, iters=1, precision="fp32", device="cpu", net_scale=1)
    again = create(weights=tiny_weights, iters=1, precision="fp32", device="cpu", net_scale=1)
    state = first.init_state()
    for left, right, T in frames[:2]:
        _, state = first.step(left, right, state, calib, T)
    left, right, T = frames[2]
    rebuilt = StreamState.from_dict(state.to_dict())
    assert rebuilt.network == state.network and rebuilt.network != again.predictor.network_id
    with pytest.raises(InputError, match=r"^tcstereo: state is from another network; start a new stream"):
        again.step(left, right, rebuilt, calib, T)
    bound = again.load_state(first.save_state(state))
    assert bound.network == again.predictor.network_id
    want, _ = first.step(left, right, state, calib, T)
    got, _ = again.step(left, right, bound, calib, T)
    assert got.info["temporal"] is True and np.array_equal(got.disparity, want.disparity)
    other = create(weights=tiny_weights, iters=2, precision="fp32", device="cpu", net_scale=1)
    with pytest.raises(InputError, match=r"^tcstereo: the saved state is of another network \(its iters is 1, this "
                                         r"one's 2\)$"):
        other.load_state(first.save_state(state))
    with pytest.raises(InputError, match=r"^bind_state: the state was made padding to a multiple of 16, this "
                                         r"predictor pads to 32$"):
        again.predictor.bind_state(dataclasses.replace(rebuilt, network=(rebuilt.network[0], 16)))


def test_a_state_saves_only_its_own_tensors(tiny_weights):
    """``fmap1`` is a view of the features of both views: saved as it is, it took their storage along."""
    method = create(weights=tiny_weights, iters=1, precision="fp32", device="cpu", net_scale=1)
    left, right, _ = _frames(1)[0]
    _, state = method.step(left, right, None, None, None)
    saved = state.to_dict()
    for name in ("disp_q", "fmap1"):
        tensor = saved[name]
        assert tensor.untyped_storage().nbytes() == tensor.numel() * tensor.element_size(), name
        assert torch.equal(tensor, getattr(state, name))
    assert saved["network"] == list(state.network) and saved["image_size"] == [32, 48]
    # a channels_last network's state is saved channels_last, as the network goes on from it
    wide = Predictor(copy.deepcopy(method.predictor.model), iters=1, precision="fp32", device="cpu",
                     channels_last=True)
    _, state = wide.step(*(torch.from_numpy(v).permute(2, 0, 1)[None].float() for v in (left, right)), None)
    fmap1 = state.to_dict()["fmap1"]
    assert fmap1.stride() == state.fmap1.stride() and fmap1.is_contiguous(memory_format=torch.channels_last)
    assert fmap1.untyped_storage().nbytes() == fmap1.numel() * fmap1.element_size()


def test_an_online_trajectory_is_saved_as_it_stood_at_its_mark():
    traj = OnlineTrajectory()
    traj.update(None, 0)
    mark = traj.mark()
    assert isinstance(mark, TrajectoryMark) and mark.poses == 1
    step = np.eye(4)
    step[0, 3] = -0.1
    traj.update(PoseEstimate(step, 50, 40, 30, 0.2, True), 1)
    failed = PoseEstimate(np.eye(4), 3, 0, 0, float("nan"), False, "too few")
    traj.update(failed, 2)
    then = OnlineTrajectory.from_dict(traj.to_dict(mark))  # as it stood after frame 0
    assert then.frame_indices == [0] and then.failures == [] and then._step is None
    now = OnlineTrajectory.from_dict(traj.to_dict())
    assert np.array_equal(now.as_array(), traj.as_array()) and now.failures == traj.failures
    # a failure goes on at constant velocity from the step restored
    assert now.update(failed, 3) is None and traj.update(failed, 3) is None
    assert np.array_equal(now.poses[-1], traj.poses[-1]) and now.poses[-1][0, 3] == pytest.approx(0.3)


def test_a_state_is_taken_by_a_network_whose_net_scale_resolves_alike(tiny_weights):
    """``auto`` and the factor it chose (1 here: the tiny preset has no width of its own) make one network
    input: a state saved by one is taken by the other, with the same result; another input size is not."""
    calib = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)
    frames = _frames(3)
    first = create(weights=tiny_weights, iters=1, precision="fp32", device="cpu", net_scale=1)
    alike = create(weights=tiny_weights, iters=1, precision="fp32", device="cpu", net_scale="auto")
    state = first.init_state()
    for left, right, T in frames[:2]:
        _, state = first.step(left, right, state, calib, T)
    left, right, T = frames[2]
    want, _ = first.step(left, right, state, calib, T)
    got, _ = alike.step(left, right, alike.load_state(first.save_state(state)), calib, T)
    assert got.info["temporal"] is True and np.array_equal(got.disparity, want.disparity)
    larger = create(weights=tiny_weights, iters=1, precision="fp32", device="cpu", net_scale=2)
    with pytest.raises(InputError, match=r"^tcstereo: frames of 48x32 \(the network sees 96x64\) after frames the network saw at 48x32; start a new "
                                         r"stream"):
        larger.step(left, right, larger.load_state(first.save_state(state)), calib, T)


def test_a_resume_that_replays_saves_points_as_it_goes(posed, tiny_weights, tmp_path, monkeypatch):
    """A resume without a point replays the finished frames; killed outright during that replay (the
    folder copied then), it leaves a point of a replayed frame, so the next resume replays no more."""
    seq, kw = posed
    net = _net(tiny_weights)
    ref, out, killed = tmp_path / "ref", tmp_path / "out", tmp_path / "killed"
    run_sequence(_config(seq, ref, **kw, **net))
    _interrupted(_config(seq, out, **kw, **net), monkeypatch, 4)  # frames 0-3 done
    (out / RESUME_POINT).unlink()
    monkeypatch.undo()
    monkeypatch.setattr(pipeline, "ResumePointSaves", functools.partial(ResumePointSaves, min_interval_s=0.0,
                                                                        max_share=math.inf))

    def copy_at(phase: str, done: int, total: int) -> None:
        if phase == "replay" and done == 3:  # frames 0-2 replayed
            shutil.copytree(out, killed)

    run_sequence(_config(seq, out, resume=True, **kw, **net), progress=copy_at)
    assert read_resume_point(killed / RESUME_POINT)[0].frame == 2
    calls = _steps(monkeypatch)
    run_sequence(_config(seq, killed, resume=True, **kw, **net))
    assert len(calls) == 3  # frame 3 replayed, 4 and 5 run
    _same_run(killed, ref)


def test_a_resume_from_a_point_keeps_the_count_of_clipped_16_bit_images(make_sequence, tmp_path, monkeypatch):
    """12-bit frames stored in 16 bits, one sample of left frame 3 above the range: the run warns at its
    end of the image set to white. Resumed from a point after frame 3, the frames before it are not read
    again, and the point's count of clipped images keeps the warning that of an uninterrupted run."""
    seq = make_sequence(tmp_path / "seq", n_frames=6, height=96, width=128, disparity=10)
    views = _twelve_bit_views(seq, tmp_path)
    kw = dict(left=views["left"], right=views["right"], auto_poses=True, formats=("npy",))
    ref, out = tmp_path / "ref", tmp_path / "out"
    run_sequence(_config(seq, ref, **kw))
    clipped = [w for w in json.loads((ref / "run.json").read_text())["warnings"] if "set to white" in w]
    assert len(clipped) == 1 and clipped[0].startswith("1 image, the first ")
    _interrupted(_config(seq, out, **kw), monkeypatch, 4, method="sgbm")
    assert read_resume_point(out / RESUME_POINT)[0].samples["clipped"] == [clipped[0].split("the first ")[1]
                                                                              .split(", holds")[0]]
    monkeypatch.undo()
    calls = _steps(monkeypatch, "sgbm")
    run_sequence(_config(seq, out, resume=True, **kw))
    assert len(calls) == 2  # frames 4 and 5: nothing before the point was read again
    assert json.loads((out / "run.json").read_text())["warnings"] == \
        json.loads((ref / "run.json").read_text())["warnings"]
