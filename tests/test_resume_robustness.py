"""A resume point that does not fit, and saving one that fails: ``--resume`` replays from the first
frame instead, with a warning, whatever restoring the point raised; a network state of other shapes or
of values the network never makes (a file made by hand, with a checksum to match) is refused when it
is bound, not at the next frame; a save that fails as the run goes is said once and the run goes on; a
changed input is named as one wherever its difference lies; and a point saved as a run stops just after
its pose file was dropped is one the next ``--resume`` goes on from."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import torch

import test_resume_point as _point
from tcstereo_cli import pipeline, resume_point
from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.pose import invert_pose
from tcstereo_cli.geometry.pose_check import PoseFileCheck
from tcstereo_cli.io.poses import Trajectory, read_poses
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import register_method
from tcstereo_cli.methods.tcstereo import TCStereoMethod, create
from tcstereo_cli.model.config import ModelConfig
from tcstereo_cli.model.padding import InputPadder
from tcstereo_cli.model.predictor import Predictor, StreamState
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.pipeline import run_sequence
from tcstereo_cli.resume_point import ResumePointSaves, content_sha256, read_resume_point
from tcstereo_cli.run_folder import RESUME_POINT
from test_method_tcstereo import TINY_CONFIG, _frames
from test_poses_auto_run import RecordingMethod
from test_run_lifecycle import _config

tiny_weights, posed = _point.tiny_weights, _point.posed  # the fixtures: the tiny network's checkpoint, a posed run
_net, _steps, _interrupted, _same_run = _point._net, _point._steps, _point._interrupted, _point._same_run
_CALIB = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)


def _rewrite_point(path: Path, change: Callable[[dict[str, Any]], None]) -> None:
    """The resume point at ``path`` changed by ``change`` (its dict as read back), with the checksum
    of what it then holds: what a file made by hand to pass the checksum looks like."""
    data = torch.load(path, weights_only=True)
    change(data)
    data["content_sha256"] = content_sha256(data)
    torch.save(data, path)


# ---------------------------------------------------------------- 1. the network state's shapes and values


@pytest.mark.parametrize(("n_downsample", "n_gru_layers", "divis_by"), [(2, 3, 32), (2, 1, 32), (3, 2, 32), (3, 3, 64)])
def test_the_shapes_a_state_is_checked_against_are_those_step_makes(n_downsample, n_gru_layers, divis_by):
    """Padded to ``divis_by``, the features at 1/2**n_downsample of that, GRU level k at 1/2**k of those:
    measured on states the network made, of sizes that pad (33x50 pads to 64x64) and a batch of 2."""
    torch.manual_seed(0)
    config = ModelConfig(**{**TINY_CONFIG, "hidden_dims": (16,) * n_gru_layers}, n_gru_layers=n_gru_layers,
                         n_downsample=n_downsample)
    predictor = Predictor(TCStereo(config).eval(), iters=1, precision="fp32", device="cpu", divis_by=divis_by)
    K = torch.tensor([[40.0, 0.0, 20.0], [0.0, 40.0, 15.0], [0.0, 0.0, 1.0]]).repeat(2, 1, 1)
    baseline, T = torch.full((2,), 0.2), torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    for h, w in [(32, 48), (33, 50), (45, 70)]:
        left = torch.rand(2, 3, h, w, generator=torch.Generator().manual_seed(h)) * 255
        _, state = predictor.step(left, torch.roll(left, -3, dims=3), None, K, baseline, T)
        made = {"disp_q": state.disp_q, "fmap1": state.fmap1, "T_world_cam": state.T_world_cam,
                **{f"net_list[{k}]": t for k, t in enumerate(state.net_list)}}
        assert {name: tuple(t.shape) for name, t in made.items()} == predictor.state_shapes((h, w), 2), (h, w)
        padded = InputPadder((h, w), divis_by).padded_size
        assert state.disp_q.shape[-2:] == (padded[0] // 2**n_downsample, padded[1] // 2**n_downsample)
        assert float(state.disp_q.min()) >= 0  # the network clamps it
        assert predictor.bind_state(state).disp_q is not None  # what it made, it takes


@pytest.fixture(scope="module")
def network_state(tiny_weights) -> tuple[TCStereoMethod, StreamState]:
    """The tiny network and its state after two posed frames of 48x32 (features 8x16, padded 32x64)."""
    method = create(weights=tiny_weights, iters=1, precision="fp32", device="cpu", net_scale=1)
    state = method.init_state()
    for left, right, T in _frames(2):
        _, state = method.step(left, right, state, _CALIB, T)
    return method, StreamState.from_dict(state.to_dict())


def _with(state: StreamState, **changes: Any) -> StreamState:
    return dataclasses.replace(state, **changes)


def _nan_at(t: torch.Tensor, value: float = math.nan) -> torch.Tensor:
    t = t.clone()
    t.view(-1)[3] = value
    return t


_NOT_FITTING: list[tuple[str, Callable[[StreamState], StreamState], str]] = [
    ("disp_q of another size", lambda s: _with(s, disp_q=torch.zeros(1, 1, 8, 12)),
     r"the state's disp_q is \[1, 1, 8, 12\]; this network makes \[1, 1, 8, 16\] on 48x32 images, 1 at a time$"),
    ("disp_q and fmap1 of another size than the images'", lambda s: _with(
        s, disp_q=torch.zeros(1, 1, 16, 16), fmap1=torch.zeros(1, 32, 16, 16)),
     r"the state's disp_q is \[1, 1, 16, 16\]; this network makes \[1, 1, 8, 16\]"),
    ("fmap1 of another size than disp_q", lambda s: _with(s, fmap1=s.fmap1[..., :8].clone()),
     r"the state's fmap1 is \[1, 32, 8, 8\]; this network makes \[1, 32, 8, 16\]"),
    ("hidden-state levels of sizes that do not halve", lambda s: _with(
        s, net_list=(s.net_list[0], s.net_list[0].clone(), s.net_list[2])),
     r"the state's net_list\[1\] is \[1, 16, 8, 16\]; this network makes \[1, 16, 4, 8\]"),
    ("a batch of 2 features to 1 disparity", lambda s: _with(s, fmap1=s.fmap1.repeat(2, 1, 1, 1)),
     r"the state's tensors are of other batch sizes \(disp_q 1, fmap1 2, T_world_cam 1, net_list\[0\] 1"),
    ("a NaN disparity", lambda s: _with(s, disp_q=_nan_at(s.disp_q)), r"the state's disp_q holds NaN or infinite"),
    ("infinite features", lambda s: _with(s, fmap1=_nan_at(s.fmap1, math.inf)), r"the state's fmap1 holds NaN or"),
    ("a NaN hidden state", lambda s: _with(s, net_list=(*s.net_list[:2], _nan_at(s.net_list[2]))),
     r"the state's net_list\[2\] holds NaN or infinite values$"),
    ("a NaN pose", lambda s: _with(s, T_world_cam=_nan_at(s.T_world_cam)), r"the state's T_world_cam holds NaN"),
    ("a pose that is no rigid motion", lambda s: _with(s, T_world_cam=s.T_world_cam * 2),
     r"the state's T_world_cam: last row of the pose must be \[0, 0, 0, 1\]"),
    ("a negative disparity", lambda s: _with(s, disp_q=s.disp_q - 1.0),
     r"the state's disp_q holds negative disparities \(down to -1\); the network makes none$"),
    ("tensors without an image size", lambda s: _with(s, image_size=None), r"the state holds disp_q, fmap1, "
     r"T_world_cam, net_list\[0\], net_list\[1\], net_list\[2\] but no image size"),
    ("an image size without a disparity", lambda s: _with(s, disp_q=None),
     r"the state of 48x32 images holds no disp_q$"),
    ("an empty image size", lambda s: _with(s, image_size=(0, 48)), r"the state's image size 48x0 is empty$"),
]


@pytest.mark.parametrize(("made", "message"), [(made, message) for _, made, message in _NOT_FITTING],
                         ids=[name for name, _, _ in _NOT_FITTING])
def test_a_state_that_does_not_fit_the_network_is_refused_when_bound(network_state, made, message):
    """Bound, each was taken: the ones of other shapes failed at the next frame in the network (a
    ValueError or torch's RuntimeError), the NaN and negative ones were used as they were."""
    method, state = network_state
    assert method.predictor.bind_state(state).network == method.predictor.network_id  # the real one fits
    with pytest.raises(InputError, match=r"^bind_state: " + message):
        method.predictor.bind_state(made(state))


# ---------------------------------------------------------------- 1, 2. a point that does not fit: replayed


def _other_images_state(data: dict[str, Any], weights: Path) -> None:
    """The network state of the point replaced by one of 48x32 images, its shapes right for them: the run's
    network sees 64x48."""
    method = create(weights=weights, iters=1, precision="fp32", device="cpu", net_scale=1)
    left, right, T = _frames(1)[0]
    _, state = _point._STEPS["tcstereo"](method, left, right, None, _CALIB, T)  # not the step a test counts
    data["method"]["stream"] = state.to_dict()


_CRAFTED = [
    ("disp_q of another size", lambda data, weights: data["method"]["stream"].update(
        disp_q=torch.zeros(1, 1, 8, 8)),
     "bind_state: the state's disp_q is [1, 1, 8, 8]; this network makes [1, 1, 16, 16] on 64x48 images, 1 at a time"),
    ("a NaN disparity", lambda data, weights: data["method"]["stream"].update(
        disp_q=_nan_at(data["method"]["stream"]["disp_q"])), "bind_state: the state's disp_q holds NaN or infinite values"),
    ("a state of other images", _other_images_state,
     "its state is of a network that saw 48x32 images; this run's sees 64x48"),
    ("a pose check's frame at infinity", lambda data, weights: data["pose_check"]["previous"].update(index=math.inf),
     "it cannot be restored: OverflowError: cannot convert float infinity to integer"),
]


@pytest.mark.parametrize(("change", "why"), [(change, why) for _, change, why in _CRAFTED],
                         ids=[name for name, _, _ in _CRAFTED])
def test_a_crafted_point_that_does_not_fit_is_said_and_the_run_replays_to_the_same_files(
        posed, tiny_weights, tmp_path, monkeypatch, change, why):
    """A point with its checksum right: the state of other shapes stopped the run with a traceback at
    the first frame after it (the network's ValueError), the state of other images with an InputError at
    each --resume, the NaN state was used, and the pose check's frame at infinity raised an OverflowError
    through ``_restored``."""
    ref, out = tmp_path / "ref", tmp_path / "out"

    def craft(path: Path) -> None:
        _rewrite_point(path, functools.partial(change, weights=tiny_weights))
        assert read_resume_point(path)[1] == ""  # it passes the checksum

    said = _point.replayed_after_spoiling(posed, tiny_weights, ref, out, monkeypatch, craft)
    assert said.startswith(f"the resume point {out / RESUME_POINT} is not used (")
    assert why in said and said.endswith("replayed from frame 0 to rebuild the state the run carries")
    _same_run(out, ref)


# ---------------------------------------------------------------- 2. whatever restoring raises


class _Saving(RecordingMethod):
    """The temporal test method of ``test_poses_auto_run`` (its state the frame count of its stream,
    recorded as ``info.k``), whose state a resume point holds."""

    name = "saving"

    def save_state(self, state: int) -> dict[str, Any]:
        return {"k": state}

    def load_state(self, data: dict[str, Any]) -> int:
        return int(data["k"])


@pytest.fixture
def saving(monkeypatch) -> Callable[..., list[_Saving]]:
    """``saving(**kwargs)`` registers ``saving`` built with those arguments; returns the made instances,
    whose ``poses`` count the steps of each run."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    made: list[_Saving] = []

    def use(**kwargs: Any) -> list[_Saving]:
        def factory() -> _Saving:
            made.append(_Saving(constant=10.0, **kwargs))
            return made[-1]

        register_method("saving", factory, "test method", replace=True)
        return made

    return use


def _saving_config(seq, out: Path, **kw: Any) -> pipeline.RunConfig:
    return _config(seq, out, method="saving", max_disp=None, **kw)


def _records(out: Path) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k != "ms"} for r in json.loads((out / "run.json").read_text())["per_frame"]]


@pytest.mark.parametrize("fault", [TypeError("an int is not a dict"), KeyError("stream"), IndexError("out of range"),
                                   RuntimeError("a tensor of odd strides"), AttributeError("no shape")])
def test_any_fault_of_restoring_a_point_is_said_and_the_run_replays(stereo_sequence, tmp_path, monkeypatch, saving,
                                                                   fault):
    """Only a ValueError was caught: any other fault of restoring the state gave a traceback."""
    seq, out, ref = stereo_sequence, tmp_path / "out", tmp_path / "ref"
    made = saving()
    run_sequence(_saving_config(seq, ref))
    saving(interrupt_at=2)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_saving_config(seq, out))
    assert read_resume_point(out / RESUME_POINT)[0].frame == 1
    monkeypatch.setattr(_Saving, "load_state", lambda self, data: (_ for _ in ()).throw(fault))
    saving()
    heard: list[str] = []
    run_sequence(_saving_config(seq, out, resume=True), warn=heard.append)
    assert len(made[-1].poses) == 4  # replayed from frame 0
    assert heard == [f"the resume point {out / RESUME_POINT} is not used (it cannot be restored: {type(fault).__name__}: "
                     f"{fault}): the finished frames are replayed from frame 0 to rebuild the state the run carries"]
    assert _records(out) == _records(ref) and not (out / RESUME_POINT).exists()


@pytest.mark.parametrize("stop", [KeyboardInterrupt, SystemExit])
def test_ctrl_c_while_a_point_is_restored_is_not_taken_for_a_bad_point(stereo_sequence, tmp_path, monkeypatch, saving,
                                                                     stop):
    seq, out = stereo_sequence, tmp_path / "out"
    saving(interrupt_at=2)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_saving_config(seq, out))
    monkeypatch.setattr(_Saving, "load_state", lambda self, data: (_ for _ in ()).throw(stop()))
    saving()
    with pytest.raises(stop):
        run_sequence(_saving_config(seq, out, resume=True))
    assert read_resume_point(out / RESUME_POINT)[0].frame == 1  # left for the next --resume


def test_a_point_holding_a_tensor_without_bytes_to_check_is_said_and_the_run_replays(stereo_sequence, tmp_path,
                                                                                  saving):
    """A sparse tensor (``torch.load(weights_only=True)`` reads one) made the checksum raise torch's
    RuntimeError through ``read_resume_point``."""
    seq, out = stereo_sequence, tmp_path / "out"
    saving(interrupt_at=2)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_saving_config(seq, out))
    data = torch.load(out / RESUME_POINT, weights_only=True)
    data["method"] = {"k": torch.zeros(3).to_sparse()}
    torch.save(data, out / RESUME_POINT)
    assert read_resume_point(out / RESUME_POINT) == (None, "its contents cannot be read (RuntimeError: unsupported "
                                                           "memory format option Contiguous)")
    made = saving()
    heard: list[str] = []
    run_sequence(_saving_config(seq, out, resume=True), warn=heard.append)
    assert len(made[-1].poses) == 4 and len(heard) == 1 and "its contents cannot be read (RuntimeError" in heard[0]


# ---------------------------------------------------------------- 3. a save that fails as the run goes


def test_a_resume_point_that_cannot_be_saved_is_said_once_and_the_run_goes_on(make_sequence, tmp_path, monkeypatch,
                                                                               saving):
    """A full disk at the second save (the first one made): the run stopped with the OutputError, as for a
    frame it could not write. It goes on, says so once, tries no save again; the point in the file, whole,
    is the one a run killed later resumes from."""
    seq = make_sequence(tmp_path / "seq", n_frames=6)
    ref, out, killed = tmp_path / "ref", tmp_path / "out", tmp_path / "killed"
    made = saving()
    run_sequence(_saving_config(seq, ref))
    _point._rewrite_run_json_every_frame(monkeypatch)
    monkeypatch.setattr(pipeline, "ResumePointSaves", functools.partial(ResumePointSaves, min_interval_s=0.0,
                                                                        max_share=math.inf))
    real, tries = resume_point.atomic_dump, []

    def full_disk(path, dump):
        tries.append(path)
        if len(tries) > 1:
            raise OutputError(f"cannot write {path}: No space left on device")
        return real(path, dump)

    monkeypatch.setattr(resume_point, "atomic_dump", full_disk)

    def copy_at(phase: str, done: int, total: int) -> None:
        if phase == "frames" and done == 4:
            shutil.copytree(out, killed)

    heard: list[str] = []
    result = run_sequence(_saving_config(seq, out), warn=heard.append, progress=copy_at)
    assert result.written == list(range(6)) and len(tries) == 2
    warning = (f"the resume point was not saved (cannot write {out / RESUME_POINT}: No space left on device); the run "
               "goes on without saving one again: a --resume after it stops goes on from the last point saved, if "
               "any, or replays the finished frames")
    assert heard == [warning]
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is True and doc["warnings"] == [warning]
    assert _records(out) == _records(ref) and not (out / RESUME_POINT).exists()
    monkeypatch.undo()
    assert read_resume_point(killed / RESUME_POINT)[0].frame == 0  # the first save's, whole
    saving()
    run_sequence(_saving_config(seq, killed, resume=True))
    assert len(made[-1].poses) == 5  # from the point after frame 0: 1-3 replayed, 4 and 5 run
    assert _records(killed) == _records(ref)


def test_a_save_into_a_removed_output_folder_still_stops_the_run(stereo_sequence, tmp_path, monkeypatch, saving):
    """The folder gone is what stops the run, not a point it could not save."""
    seq, out = stereo_sequence, tmp_path / "out"
    _point._rewrite_run_json_every_frame(monkeypatch)
    monkeypatch.setattr(pipeline, "ResumePointSaves", functools.partial(ResumePointSaves, min_interval_s=0.0,
                                                                        max_share=math.inf))
    real_save = ResumePointSaves.save

    def removed(self, point):
        shutil.rmtree(out)
        return real_save(self, point)

    monkeypatch.setattr(ResumePointSaves, "save", removed)
    saving()
    with pytest.raises(OutputError, match=r"^the output folder .* was removed while the run wrote into it"):
        run_sequence(_saving_config(seq, out))


# ---------------------------------------------------------------- 4. a changed input, wherever its difference lies


_FRESH = "use --overwrite for a fresh run, or another -o"


def test_a_frame_folder_with_a_frame_added_is_named_as_the_input_that_changed(stereo_sequence, tmp_path):
    """Its frame count (and the frame range) differs before its fingerprint: the refusal was of "other
    options: LEFT's frame count 4 then 5, RIGHT's frame count 4 then 5, --end 4 then 5"."""
    seq, out = stereo_sequence, tmp_path / "out"
    run_sequence(_config(seq, out))
    newest = json.loads((out / "run.json").read_text())["settings"]["inputs"]["left"]["fingerprint"]["newest_ns"]
    for view in (seq.left, seq.right):
        shutil.copy(view / "000003.png", view / "000004.png")
        os.utime(view / "000004.png", ns=(newest + 10**9,) * 2)
    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, resume=True))
    assert str(caught.value) == (f"--resume: the input {seq.left.resolve()} changed since {out / 'run.json'} was made "
                                 f"(000004.png was modified since); {_FRESH}")


def test_an_input_given_by_another_path_is_named_as_an_option_not_as_a_changed_file(stereo_sequence, tmp_path):
    """Its contents' fingerprint differs too (it is another file): the option differs, which the refusal
    names, as before (a guard of the rule above: a changed input is one at the same path)."""
    seq, out = stereo_sequence, tmp_path / "out"
    poses, other = tmp_path / "poses.txt", tmp_path / "other.txt"
    poses.write_bytes(seq.poses_tum.read_bytes())
    other.write_text(poses.read_text() + "# edited\n")  # the same poses, other bytes

    def config(path: Path, **kw: Any) -> pipeline.RunConfig:
        return _config(seq, out, trajectory=read_poses(path), poses_path=path, pose_format="tum", **kw)

    run_sequence(config(poses))
    with pytest.raises(InputError) as caught:
        run_sequence(config(other, resume=True))
    assert str(caught.value) == (f"--resume: {out / 'run.json'} was made with other options: --poses {poses.resolve()} "
                                 f"then {other.resolve()}; give the same options, or {_FRESH}")


# ---------------------------------------------------------------- 5. a pose file dropped just before Ctrl-C


def _inverted_poses(make_sequence, root: Path):
    """A 5-frame 128x96 sequence and its pose file inverted (world-to-camera): the check finds pair 0-1
    in doubt before frame 1 runs, and drops the file from frame 1 on before frame 2 runs."""
    seq = make_sequence(root / "seq", n_frames=5, height=96, width=128, disparity=10)
    true = read_poses(seq.poses_tum)
    inverted = Trajectory(np.stack([invert_pose(T) for T in true.T_world_cam]), true.timestamps)
    return seq, dict(trajectory=inverted, poses_path=seq.poses_tum)


def test_a_point_saved_as_a_run_stops_just_after_its_pose_file_was_dropped_is_resumed_from(
        make_sequence, tmp_path, saving):
    """Ctrl-C in frame 2, after the check dropped the file: the point of frame 1 was saved as it was
    before (no drop, frame 1's record as in doubt) while run.json recorded the drop and frame 1 as
    ``pose_dropped``, so that no --resume could use it: each replayed every frame."""
    seq, kw = _inverted_poses(make_sequence, tmp_path)
    ref, out = tmp_path / "ref", tmp_path / "out"
    made = saving()
    run_sequence(_saving_config(seq, ref, **kw))
    saving(interrupt_at=2)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_saving_config(seq, out, **kw))
    doc = json.loads((out / "run.json").read_text())
    assert doc["poses"]["dropped_from"] == 1 and [r.get("pose_dropped") for r in doc["per_frame"]] == [None, True]
    point = read_resume_point(out / RESUME_POINT)[0]
    assert (point.frame, point.dropped) == (1, doc["poses"])
    saving()
    heard: list[str] = []
    run_sequence(_saving_config(seq, out, resume=True, **kw), warn=heard.append)
    assert len(made[-1].poses) == 3  # frames 2-4: none replayed
    assert [p is None for p in made[-1].poses] == [True, True, True]  # without the dropped file's poses
    assert heard == [doc["poses"]["warning"]]  # said once, as the uninterrupted run said it
    assert _records(out) == _records(ref) and not (out / RESUME_POINT).exists()
    ref_doc, out_doc = (json.loads((d / "run.json").read_text()) for d in (ref, out))
    assert out_doc["poses"] == ref_doc["poses"] and out_doc["warnings"] == ref_doc["warnings"]


def test_a_resume_stopped_just_after_the_pose_file_was_dropped_leaves_a_point_the_next_one_takes(
        make_sequence, tmp_path, monkeypatch, saving):
    """Stopped before the check of frame 2, the run leaves the point of frame 1 (in doubt); resumed from
    it and stopped in frame 2, after the check dropped the file, the resume left that point, which no longer
    fitted the record."""
    seq, kw = _inverted_poses(make_sequence, tmp_path)
    ref, out = tmp_path / "ref", tmp_path / "out"
    made = saving()
    run_sequence(_saving_config(seq, ref, **kw))
    real_check = PoseFileCheck.check

    def stop_at_frame_2(self, index, *args):
        if index == 2:
            raise KeyboardInterrupt
        return real_check(self, index, *args)

    monkeypatch.setattr(PoseFileCheck, "check", stop_at_frame_2)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_saving_config(seq, out, **kw))
    monkeypatch.undo()
    point = read_resume_point(out / RESUME_POINT)[0]
    assert (point.frame, point.dropped) == (1, None)
    saving(interrupt_at=0)  # the resume goes on from frame 1's point, and stops in frame 2
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_saving_config(seq, out, resume=True, **kw))
    assert read_resume_point(out / RESUME_POINT)[0].dropped == json.loads((out / "run.json").read_text())["poses"]
    saving()
    run_sequence(_saving_config(seq, out, resume=True, **kw))
    assert len(made[-1].poses) == 3  # frames 2-4: none replayed
    assert _records(out) == _records(ref) and not (out / RESUME_POINT).exists()
