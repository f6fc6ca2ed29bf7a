"""What ``tcstereo run`` may take of an output folder and of an earlier run there: another tool's
``run.json`` is no run, ``--overwrite`` removes only what a run recorded, ``--resume`` refuses inputs
whose files changed and takes options resolved alike, a resumed run leaves no stale video, and the
messages of a folder that cannot be taken say what is wrong."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.video import VideoWriter
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import MethodOutput, register_method
from tcstereo_cli.pipeline import RunConfig, run_sequence


def _config(seq, out: Path, **kw: Any) -> RunConfig:
    base = dict(left=seq.left, right=seq.right, out_dir=out, calib=read_calibration(seq.calib), method="sgbm",
                max_disp=16, video=False)
    base.update(kw)
    return RunConfig(**base)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _dataset(seq, folder: Path, record: str) -> dict[str, bytes]:
    """A dataset's folder as synth writes one (ground truth disp/, depth/, pose files) holding a
    ``run.json`` of another tool (``record``); returns its files."""
    for sub, ext in (("disp", "png"), ("disp", "npy"), ("depth", "npy")):
        (folder / sub).mkdir(parents=True, exist_ok=True)
        for i in range(seq.n_frames):
            (folder / sub / f"{i:06d}.{ext}").write_bytes(f"ground truth {sub} {i}".encode())
    (folder / "poses_tum.txt").write_bytes(seq.poses_tum.read_bytes())
    (folder / "poses_kitti.txt").write_bytes(seq.poses_kitti.read_bytes())
    (folder / "run.json").write_text(record)
    return _files(folder)


# ---------------------------------------------------------------- another tool's run.json


@pytest.mark.parametrize(("record", "said"), [
    ('{"experiment": "x"}', 'it does not say "tool": "tcstereo"'),
    ('{"tool": "tcstereo bench", "settings": {}}', 'it says "tool": "tcstereo bench"'),
    ("[1, 2]", 'it does not say "tool": "tcstereo"'),
    ("not json", "is not JSON: Expecting value"),
])
def test_a_dataset_with_another_tool_s_run_json_is_no_earlier_run_and_overwrite_deletes_nothing(
        stereo_sequence, tmp_path, record, said):
    """``--overwrite`` took another tool's run.json for a run's and deleted the dataset's disp/*.png,
    *.npy, depth/ and pose files: the folder is one holding other files, refused either way."""
    data = tmp_path / "data"
    before = _dataset(stereo_sequence, data, record)
    for overwrite in (False, True):
        with pytest.raises(OutputError) as caught:
            run_sequence(_config(stereo_sequence, data, end=2, overwrite=overwrite))
        message = str(caught.value)
        assert message.startswith(f"{data} holds run.json, poses_tum.txt, poses_kitti.txt, disp, depth but no tcstereo "
                                  f"run ({data / 'run.json'} ")
        assert said in message and message.endswith("; a run would write over them: choose another -o")
        assert "earlier run" not in message
    with pytest.raises(InputError, match=rf"^--resume: {data / 'run.json'} .*; nothing to resume$"):
        run_sequence(_config(stereo_sequence, data, end=2, resume=True))
    assert _files(data) == before


def test_tcstereo_run_says_another_tool_s_run_json_is_not_a_run_in_one_line(stereo_sequence, tmp_path):
    seq, data = stereo_sequence, tmp_path / "seqE"
    before = _dataset(seq, data, '{"experiment": "x"}')
    args = [seq.left, seq.right, "--calib", seq.calib, "--method", "sgbm", "-q", "-o", data, "--end", "2", "--no-video"]
    for extra in ([], ["--overwrite"]):
        result = CliRunner().invoke(cli, ["run", *map(str, args), *extra])
        assert result.exit_code == 1 and "Traceback" not in result.output
        assert result.output == (f"Error: {data} holds run.json, poses_tum.txt, poses_kitti.txt, disp, depth but no "
                                 f"tcstereo run ({data / 'run.json'} is not a tcstereo run's record: it does not say "
                                 '"tool": "tcstereo"); a run would write over them: choose another -o\n')
    assert _files(data) == before


def test_an_input_folder_as_output_is_refused_leaving_it_as_it_was(stereo_sequence, tmp_path):
    """``-o`` the left frames' folder ran (exit 0) and wrote run.json, report.md and disp/ among the
    frames, which later runs then warned about as stray files."""
    seq = stereo_sequence
    before = _files(seq.left)
    (tmp_path / "link").symlink_to(seq.left)
    for out in (seq.left, seq.right, tmp_path / "link"):
        result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "--calib", str(seq.calib), "--method",
                                          "sgbm", "-q", "-o", str(out), "--no-video"])
        assert result.exit_code == 1 and "Traceback" not in result.output
        view = seq.left if out != seq.right else seq.right
        assert result.output == (f"Error: -o {out} is the input folder {view}: the run's files would lie among its "
                                 "frames; choose another -o\n")
    # the frames given as a glob: the glob's folder (the reviewer's 'gl/*.png' -o gl ran, exit 0)
    result = CliRunner().invoke(cli, ["run", str(seq.left / "*.png"), str(seq.right / "*.png"), "--calib",
                                      str(seq.calib), "--method", "sgbm", "-q", "-o", str(seq.left), "--no-video"])
    assert result.output == (f"Error: -o {seq.left} is the input folder {seq.left}: the run's files would lie among "
                             "its frames; choose another -o\n")
    assert _files(seq.left) == before


@pytest.mark.parametrize("edit", [
    {"settings": {}},  # what it wrote is not said
    {"settings": {"frames": {"start": 0, "end": 4, "stride": 1}, "outputs": {"formats": ["png", "../../x"]}}},
])
def test_overwrite_removes_nothing_by_name_when_the_record_does_not_say_what_its_run_wrote(
        stereo_sequence, tmp_path, edit):
    """A tcstereo record whose settings cannot be read: the frame files were once removed by their
    names alone (``NNNNNN.*`` in disp/, ...), which may be a dataset's."""
    out = tmp_path / "out"
    run_sequence(_config(stereo_sequence, out, formats=("png", "npy")))
    doc = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps({**doc, **edit}))
    before = _files(out)
    with pytest.raises(OutputError, match=r"^.*out/run\.json does not say which files its run wrote \(its settings "
                                          r"cannot be read: .*\); --overwrite removes nothing by name alone: remove "
                                          r"them yourself, or choose another -o$"):
        run_sequence(_config(stereo_sequence, out, overwrite=True))
    assert _files(out) == before


def test_overwrite_removes_no_pose_file_a_record_names_outside_the_run_s_files(stereo_sequence, tmp_path):
    out = tmp_path / "out"
    run_sequence(_config(stereo_sequence, out))
    mine = tmp_path / "mine.txt"
    mine.write_text("a user's")
    doc = json.loads((out / "run.json").read_text())
    doc["poses"] = {"files": ["../mine.txt", "poses_tum.txt"]}
    (out / "run.json").write_text(json.dumps(doc))
    (out / "poses_tum.txt").write_text("the run's")
    run_sequence(_config(stereo_sequence, out, end=2, overwrite=True))
    assert mine.read_text() == "a user's" and not (out / "poses_tum.txt").exists()


# ---------------------------------------------------------------- what a folder that cannot be taken says


def test_a_run_json_that_is_a_folder_is_named_as_one(stereo_sequence, tmp_path):
    out = tmp_path / "rjd"
    (out / "run.json").mkdir(parents=True)
    with pytest.raises(OutputError, match=rf"^{out} holds run\.json but no tcstereo run \({out / 'run.json'} is a "
                                          r"folder, not a run's record\); a run would write over them"):
        run_sequence(_config(stereo_sequence, out))
    with pytest.raises(InputError, match=rf"^--resume: {out / 'run.json'} is a folder, not a run's record; nothing "
                                         r"to resume$"):
        run_sequence(_config(stereo_sequence, out, resume=True))
    assert [p.name for p in out.iterdir()] == ["run.json"]


def test_a_broken_symbolic_link_as_output_folder_is_named_as_one(stereo_sequence, tmp_path):
    out = tmp_path / "brk"
    out.symlink_to("nowhere")
    with pytest.raises(OutputError, match=rf"^{out}: output path is a broken symbolic link \(to nowhere, which does "
                                          r"not exist\); create that folder, or choose another -o$"):
        run_sequence(_config(stereo_sequence, out))
    assert out.is_symlink() and not out.exists()


# ---------------------------------------------------------------- --resume: the inputs' files


def test_resume_refuses_an_image_frame_changed_since_naming_it(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "out"
    run_sequence(_config(seq, out))
    fingerprint = json.loads((out / "run.json").read_text())["settings"]["inputs"]["left"]["fingerprint"]
    assert fingerprint["files"] == 4
    (out / "disp" / "000003.png").unlink()
    assert run_sequence(_config(seq, out, resume=True)).written == [3]  # the same files resume
    frame = seq.left / "000002.png"
    frame.write_bytes(frame.read_bytes())  # rewritten: a later modification time
    os.utime(frame, ns=(fingerprint["newest_ns"] + 10**9,) * 2)
    with pytest.raises(InputError, match=rf"^--resume: the input {seq.left.resolve()} changed since {out / 'run.json'} "
                                         r"was made \(000002\.png was modified since\); use --overwrite for a fresh "
                                         r"run, or another -o$"):
        run_sequence(_config(seq, out, resume=True))


def _videos(seq, root: Path) -> tuple[Path, Path]:
    """The sequence's views as two mp4 files in ``root``."""
    import cv2

    paths = root / "left.mp4", root / "right.mp4"
    for folder, path in zip((seq.left, seq.right), paths):
        with VideoWriter(path, fps=10) as vw:
            for frame in sorted(folder.iterdir()):
                vw.write(cv2.cvtColor(cv2.imread(str(frame)), cv2.COLOR_BGR2RGB))
    return paths


def test_resume_refuses_a_video_replaced_by_another_of_its_length(stereo_sequence, tmp_path):
    """A brightened copy of the same length resumed: frames 0-1 from the old video, 2-3 from the new."""
    seq, out = stereo_sequence, tmp_path / "out"
    left, right = _videos(seq, tmp_path)
    run_sequence(_config(seq, out, left=left, right=right))
    doc = json.loads((out / "run.json").read_text())
    assert doc["settings"]["inputs"]["left"]["fingerprint"] == {"size": left.stat().st_size,
                                                                "mtime_ns": left.stat().st_mtime_ns}
    for i in (2, 3):
        (out / "disp" / f"{i:06d}.png").unlink()
    brighter = tmp_path / "brighter"
    brighter.mkdir()
    os.replace(_videos(seq, brighter)[0], left)  # same frames, a new file
    with pytest.raises(InputError, match=rf"^--resume: the input {left.resolve()} changed since {out / 'run.json'} was "
                                         r"made \(its size or modification time differs\); use --overwrite for a "
                                         r"fresh run, or another -o$"):
        run_sequence(_config(seq, out, left=left, right=right, resume=True))
    # a run recorded before the fingerprints were is not compared on them
    for view in ("left", "right"):
        del doc["settings"]["inputs"][view]["fingerprint"]
    (out / "run.json").write_text(json.dumps(doc))
    assert run_sequence(_config(seq, out, left=left, right=right, resume=True)).written == [2, 3]


# ---------------------------------------------------------------- --resume: options resolved alike


class _Resolving:
    """A test method whose ``device`` option resolves as the network's does: None and ``auto`` to
    ``cpu`` here."""

    name = "resolving"
    temporal = False

    def __init__(self, device: str | None = None) -> None:
        self.device = "cpu" if device in (None, "auto") else device

    def init_state(self) -> None:
        return None

    def step(self, left, right, state, calib, T_world_cam):
        return MethodOutput(np.full(left.shape[:2], 3.0, np.float32), {}), state

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "device": self.device}


def test_resume_takes_options_given_at_what_the_run_resolved_them_to(stereo_sequence, tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    register_method("resolving", _Resolving, "test method", options=("device",))
    seq, out = stereo_sequence, tmp_path / "out"
    run_sequence(_config(seq, out, method="resolving", max_disp=None))  # device left at auto: the CPU
    (out / "disp" / "000003.png").unlink()
    assert run_sequence(_config(seq, out, method="resolving", max_disp=None, method_options={"device": "cpu"},
                                resume=True)).written == [3]
    assert run_sequence(_config(seq, out, method="resolving", max_disp=None, method_options={"device": "auto"},
                                resume=True)).written == []
    with pytest.raises(InputError, match=r"other options: --device cpu then gpu; give the same options, or use "
                                         r"--overwrite for a fresh run, or another -o$"):
        run_sequence(_config(seq, out, method="resolving", max_disp=None, method_options={"device": "gpu"},
                             resume=True))
    # SGBM: the default block size given, or another
    sgbm_out = tmp_path / "sgbm"
    run_sequence(_config(seq, sgbm_out))
    assert run_sequence(_config(seq, sgbm_out, method_options={"block_size": 5}, resume=True)).written == []
    with pytest.raises(InputError, match=r"other options: --block-size 5 then 7; give the same options"):
        run_sequence(_config(seq, sgbm_out, method_options={"block_size": 7}, resume=True))


# ---------------------------------------------------------------- --resume: the earlier video


def test_a_resume_that_writes_frames_without_video_removes_the_stale_video(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "out"
    run_sequence(_config(seq, out, video=True))
    video = out / "disparity.mp4"
    record = json.loads((out / "run.json").read_text())["video"]
    assert video.is_file() and record["frames"] == 4
    # nothing to write: the video still shows every frame, and the record keeps it
    assert run_sequence(_config(seq, out, resume=True)).written == []
    assert video.is_file() and json.loads((out / "run.json").read_text())["video"] == record
    # a frame written anew: the earlier video is gone, and a warning says so
    (out / "disp" / "000002.png").unlink()
    warned: list[str] = []
    assert run_sequence(_config(seq, out, resume=True), warn=warned.append).written == [2]
    note = (f"removed the earlier {video} of 4 frames: the frames written now are not in it (--no-video); a --resume "
            "without --no-video renders it again")
    doc = json.loads((out / "run.json").read_text())
    assert not video.exists() and doc["video"] is None and warned == [note] and note in doc["warnings"]
    # with video, a resumed run that writes frames renders it again
    (out / "disp" / "000001.png").unlink()
    assert run_sequence(_config(seq, out, video=True, resume=True), warn=warned.append).written == [1]
    assert video.is_file() and json.loads((out / "run.json").read_text())["video"]["frames"] == 4 and len(warned) == 1
    # nothing to write and --no-video: the record keeps naming the video, which --overwrite then removes
    assert run_sequence(_config(seq, out, resume=True)).written == []
    run_sequence(_config(seq, out, end=2, overwrite=True))
    assert not video.exists() and sorted(p.name for p in (out / "disp").iterdir()) == ["000000.png", "000001.png"]


class _WithPreset(_Resolving):
    """A test method whose ``preset`` option resolves as tcstereo's does: None to its weights' own
    (``fast``), which its description records under ``weights``."""

    name = "preset"

    def __init__(self, preset: str | None = None) -> None:
        super().__init__()
        self.preset = preset or "fast"

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "weights": {"preset": self.preset}}


def test_resume_takes_the_preset_the_weights_have(stereo_sequence, tmp_path, monkeypatch):
    """``--resume --preset fast`` of a run that left the preset to the weights (fast) was refused
    as "method.options.preset differs"; another preset still is."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    register_method("preset", _WithPreset, "test method", options=("preset",))
    seq, out = stereo_sequence, tmp_path / "out"
    run_sequence(_config(seq, out, method="preset", max_disp=None))
    (out / "disp" / "000003.png").unlink()
    assert run_sequence(_config(seq, out, method="preset", max_disp=None, method_options={"preset": "fast"},
                                resume=True)).written == [3]
    with pytest.raises(InputError, match=r"other options: --preset fast then official; give the same options"):
        run_sequence(_config(seq, out, method="preset", max_disp=None, method_options={"preset": "official"},
                             resume=True))
