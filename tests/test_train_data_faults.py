"""Faults of training data that were tracebacks or silence: pool shards that are none, folders
holding part of a sequence, TartanAir trajectories without poses or all in the test split,
depth files that are no ``.npy``, implausible calibrations, and the pool renderer's options."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from test_train_data import NO_AUG, _fake_sequence, _fake_tartanair
from tcstereo_cli.errors import InputError
from tcstereo_cli.train.data import SequenceFolderSource, TartanAirSource
from tcstereo_cli.train.pool import PoolSource, render_pool

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pool(tmp_path_factory) -> Path:
    """A pool of one shard of one 2-frame clip at 32x64."""
    root = tmp_path_factory.mktemp("pool")
    render_pool(root, shards=1, clips=1, frames=2, size=(32, 64), seed=3)
    return root


def _bad_pool(tmp_path: Path, name: str, data: bytes) -> Path:
    """A pool folder ``name`` whose one shard holds ``data``; returns the shard."""
    (tmp_path / name).mkdir()
    shard = tmp_path / name / "pool-0000.pt"
    shard.write_bytes(data)
    return shard


def _saved(obj: object) -> bytes:
    """What ``torch.save`` writes of ``obj``."""
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


# ----------------------------------------------------------------------------- 1. pool shards


def test_a_pool_shard_that_is_none_is_refused_in_one_line_naming_it(pool: Path, tmp_path: Path) -> None:
    good = (pool / "pool-0000.pt").read_bytes()
    shard = torch.load(pool / "pool-0000.pt", weights_only=True)
    narrow = {**shard, "right": shard["right"][..., :32]}
    cases = {
        "junk": (b"junk\n", r"not a zip archive, as torch\.save writes them"),
        "empty": (b"", r"not a zip archive, as torch\.save writes them"),
        "cut": (good[:len(good) // 2], r"cut short: its zip archive has no end record; was it copied only in part\?"),
        "foreign": (_saved({"a": 1}), r"its keys are 'a'; a shard's are left, right, disp, T_world_cam, K, baseline"),
        "list": (_saved([1, 2]), r"it holds a list, not a dict of clips"),
        "lacking": (_saved({k: v for k, v in shard.items() if k != "disp"}),
                    r"it has no disp; a shard holds left, right, disp, T_world_cam, K, baseline"),
        "objects": (_saved({**shard, "left": np.zeros(3)}),
                    r"it holds objects other than tensors and plain values, or a damaged record of them"),
        "narrow": (_saved(narrow), r"its right is \[1, 2, 3, 32, 32\]; with its left \[1, 2, 3, 32, 64\] it must "
                                   r"be \[1, 2, 3, 32, 64\] \(\[N, T, 3, H, W\]\)"),
    }
    for name, (data, why) in cases.items():
        path = _bad_pool(tmp_path, name, data)
        with pytest.raises(InputError, match=rf"^{re.escape(str(path))}: not a pool shard \({why}\)$"):
            PoolSource(path.parent, frames=2, crop=(32, 64))


def test_the_cli_says_a_bad_shard_in_one_line(tmp_path: Path, monkeypatch) -> None:
    from tcstereo_cli.cli.main import cli

    path = _bad_pool(tmp_path, "pool_bad", b"junk\n")
    res = CliRunner().invoke(cli, ["train", "--data", f"pool:{path.parent}", "--steps", "1", "--batch", "1",
                                   "--crop", "32x64", "--val-presets", "none", "--out", str(tmp_path / "o"), "-q"])
    assert res.exit_code == 1, res.output
    assert res.output == f"Error: {path}: not a pool shard (not a zip archive, as torch.save writes them)\n"


def test_a_shard_written_over_while_training_is_named_not_a_crash(pool: Path, tmp_path: Path) -> None:
    """Shards are memory-mapped: reading one cut short in place killed the process (SIGBUS)."""
    copy = tmp_path / "p"
    copy.mkdir()
    (copy / "pool-0000.pt").write_bytes((pool / "pool-0000.pt").read_bytes())
    code = (
        "import sys, numpy as np\n"
        "from tcstereo_cli.errors import InputError\n"
        "from tcstereo_cli.train.pool import PoolSource\n"
        f"src = PoolSource({str(copy)!r}, frames=2, crop=(32, 64))\n"
        "src.sample(1, np.random.default_rng(0))\n"
        f"with open({str(copy / 'pool-0000.pt')!r}, 'r+b') as f:\n"
        "    f.truncate(1000)\n"
        "try:\n"
        "    src.sample(1, np.random.default_rng(0))\n"
        "except InputError as err:\n"
        "    print(err)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, (res.returncode, res.stderr[-2000:])
    size = (pool / "pool-0000.pt").stat().st_size
    assert res.stdout == (f"{copy / 'pool-0000.pt'}: the pool shard was written over since training started "
                          f"({size} bytes, now 1000 bytes); its clips cannot be read\n")


def test_a_shard_replaced_by_renaming_is_still_read_as_loaded(pool: Path, tmp_path: Path) -> None:
    copy = tmp_path / "p"
    copy.mkdir()
    (copy / "pool-0000.pt").write_bytes((pool / "pool-0000.pt").read_bytes())
    src = PoolSource(copy, frames=2, crop=(32, 64))
    before = src.sample(1, np.random.default_rng(0))
    (tmp_path / "other").write_bytes(b"junk")
    (tmp_path / "other").replace(copy / "pool-0000.pt")  # as render_pool writes: a new file
    after = src.sample(1, np.random.default_rng(0))
    assert torch.equal(before["left"], after["left"])


# ----------------------------------------------------------------------------- 2. part of a sequence


def test_folders_with_part_of_a_sequence_are_left_out_naming_what_the_first_lacks(tmp_path: Path) -> None:
    for name in ("a", "b", "c"):
        _fake_sequence(tmp_path / name, 3)
    (tmp_path / "b" / "calib.json").unlink()
    for part in ("right", "disp"):
        for f in (tmp_path / "c" / part).iterdir():
            f.unlink()
        (tmp_path / "c" / part).rmdir()
    (tmp_path / "run" / "disp").mkdir(parents=True)  # what tcstereo run writes: no part of a sequence
    np.save(tmp_path / "run" / "disp" / "000000.npy", np.ones((4, 4), dtype=np.float32))
    (tmp_path / "run" / "run.json").write_text("{}")
    src = SequenceFolderSource(tmp_path, frames=2, augment=NO_AUG)
    assert [s.folder for s in src.sequences] == [tmp_path / "a"]
    assert src.notes == (f"{tmp_path}: 2 of 3 folders with part of a sequence (left/ right/ disp/ calib.json) lack "
                         f"the rest and are left out, the first {tmp_path / 'b'} (no calib.json)",)
    # with a short sequence too: both notes, the folders first
    _fake_sequence(tmp_path / "d", 1)
    src = SequenceFolderSource(tmp_path, frames=2, augment=NO_AUG)
    assert len(src.notes) == 2 and src.notes[0].startswith(f"{tmp_path}: 2 of 4 folders with part of a sequence")
    assert "1 of 2 sequences has fewer than 2 frames" in src.notes[1]


def test_no_whole_sequence_folder_names_the_folders_that_hold_part_of_one(tmp_path: Path) -> None:
    one = tmp_path / "one"
    _fake_sequence(one / "b", 3)
    (one / "b" / "calib.json").unlink()
    with pytest.raises(InputError, match=rf"^{re.escape(str(one))}: no sequence folder \(left/ right/ disp/ "
                                         rf"calib\.json\) found; {re.escape(str(one / 'b'))} holds part of a "
                                         r"sequence \(no calib\.json\)$"):
        SequenceFolderSource(one, frames=2, augment=NO_AUG)
    # the folder itself, lacking two of the four
    _fake_sequence(tmp_path / "self", 3)
    (tmp_path / "self" / "calib.json").unlink()
    for f in (tmp_path / "self" / "disp").iterdir():
        f.unlink()
    (tmp_path / "self" / "disp").rmdir()
    with pytest.raises(InputError, match=rf"; {re.escape(str(tmp_path / 'self'))} holds part of a sequence "
                                         r"\(no disp/ or calib\.json\)$"):
        SequenceFolderSource(tmp_path / "self", frames=2, augment=NO_AUG)
    # two: how many, and the first
    _fake_sequence(one / "c", 3)
    for f in (one / "c" / "right").iterdir():
        f.unlink()
    (one / "c" / "right").rmdir()
    with pytest.raises(InputError, match=rf"found; 2 folders hold part of a sequence, the first "
                                         rf"{re.escape(str(one / 'b'))} \(no calib\.json\)$"):
        SequenceFolderSource(one, frames=2, augment=NO_AUG)
    # whole sequences that are all too short: the refusal names the partial folders too
    _fake_sequence(one / "d", 1)
    with pytest.raises(InputError, match=rf"the longest of its 1, {re.escape(str(one / 'd'))}, has 1; besides, "
                                         rf"2 folders hold part of a sequence, the first {re.escape(str(one / 'b'))} "
                                         r"\(no calib\.json\)$"):
        SequenceFolderSource(one, frames=2, augment=NO_AUG)


def test_the_cli_warns_of_partial_folders_and_implausible_baselines(tmp_path: Path, monkeypatch) -> None:
    """The notes reach the user as the short-sequence one does: one warning line each when
    training starts, and training goes on with the rest."""
    from test_train_user_faults import train_tiny_from_cli

    data = tmp_path / "data"
    _fake_sequence(data / "a", 3)
    calib = json.loads((data / "a" / "calib.json").read_text())
    (data / "a" / "calib.json").write_text(json.dumps({**calib, "baseline": 5000}))
    _fake_sequence(data / "b", 3)
    (data / "b" / "calib.json").unlink()
    res = train_tiny_from_cli(data, tmp_path / "o", monkeypatch)
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0] == (f"warning: {data}: 1 of 2 folders with part of a sequence (left/ right/ disp/ calib.json) "
                        f"lacks the rest and is left out, the first {data / 'b'} (no calib.json)")
    assert lines[1].startswith(f"warning: {data / 'a' / 'calib.json'}: the baseline is 5000 m; if the calibration "
                               "is in millimetres")
    assert res.output.count("warning:") == 2


# ----------------------------------------------------------------------------- 3. / 4. TartanAir


def test_a_tartanair_trajectory_without_poses_is_refused_naming_the_file(tmp_path: Path) -> None:
    _fake_tartanair(tmp_path, "office/Easy/P000", 2, depth_m=4.0)
    d = _fake_tartanair(tmp_path, "office/Easy/P001", 2, depth_m=4.0)
    (d / "pose_left.txt").unlink()
    with pytest.raises(InputError, match=rf"^{re.escape(str(d / 'pose_left.txt'))}: missing \(the TartanAir "
                                         rf"trajectory {re.escape(str(d))} holds image_left/ image_right/ "
                                         r"depth_left/; training on it needs its poses\)$"):
        TartanAirSource(tmp_path, frames=2, augment=NO_AUG)
    # a test trajectory is left out before it is read: without its poses it is not refused
    (tmp_path / "office/Easy/P001").rename(tmp_path / "office/Easy/P006")
    assert [s.folder for s in TartanAirSource(tmp_path, frames=2, augment=NO_AUG).sequences] == [
        tmp_path / "office/Easy/P000"]


def test_only_test_split_trajectories_are_said_to_be_left_out_as_such(tmp_path: Path) -> None:
    one = _fake_tartanair(tmp_path / "one", "abandonedfactory/Easy/P002", 2, depth_m=4.0)
    with pytest.raises(InputError, match=rf"^{re.escape(str(tmp_path / 'one'))}: no TartanAir trajectory to train "
                                         rf"on: the one found, {re.escape(str(one))}, is one of the reference's 20 "
                                         r"test trajectories, which training leaves out$"):
        TartanAirSource(tmp_path / "one", frames=2, augment=NO_AUG)
    with pytest.raises(InputError, match=rf"the one found, {re.escape(str(one))}, is one of the reference's 20"):
        TartanAirSource(one, frames=2, augment=NO_AUG)  # the trajectory itself
    _fake_tartanair(tmp_path / "two", "abandonedfactory/Easy/P002", 2, depth_m=4.0)
    _fake_tartanair(tmp_path / "two", "office/Hard/P006", 2, depth_m=4.0)
    with pytest.raises(InputError, match=rf"^{re.escape(str(tmp_path / 'two'))}: no TartanAir trajectory to train "
                                         r"on: the 2 found \(abandonedfactory/Easy/P002 and office/Hard/P006\) are "
                                         r"among the reference's 20 test trajectories, which training leaves out$"):
        TartanAirSource(tmp_path / "two", frames=2, augment=NO_AUG)


# ----------------------------------------------------------------------------- 5. depth files


def test_a_depth_file_that_is_no_npy_is_said_so(tmp_path: Path) -> None:
    d = _fake_tartanair(tmp_path / "later", "office/Easy/P001", 3, depth_m=4.0)
    bad = d / "depth_left" / "000001_left_depth.npy"
    bad.write_text("junk\n")
    src = TartanAirSource(tmp_path / "later", frames=3, augment=NO_AUG)  # only the first frame is read up front
    with pytest.raises(InputError, match=rf"^{re.escape(str(bad))}: not a depth array \(not a NumPy \.npy file\)$"):
        src.sample(1, np.random.default_rng(0))
    d = _fake_tartanair(tmp_path / "first", "office/Easy/P001", 3, depth_m=4.0)
    bad = d / "depth_left" / "000000_left_depth.npy"
    bad.write_text("junk\n")
    with pytest.raises(InputError, match=rf"^{re.escape(str(bad))}: not a depth array \(not a NumPy \.npy file\)$"):
        TartanAirSource(tmp_path / "first", frames=3, augment=NO_AUG)


# ----------------------------------------------------------------------------- 6. calibration


def test_an_implausible_baseline_is_said_once_per_sequence_kept(tmp_path: Path) -> None:
    from tcstereo_cli.calibration_fit import calibration_warnings
    from tcstereo_cli.geometry.camera import StereoCalibration

    for name, n in (("a", 3), ("b", 3), ("short", 1), ("fine", 3)):
        _fake_sequence(tmp_path / name, n)
        if name != "fine":
            calib = json.loads((tmp_path / name / "calib.json").read_text())
            (tmp_path / name / "calib.json").write_text(json.dumps({**calib, "baseline": 5000}))
    src = SequenceFolderSource(tmp_path, frames=2, augment=NO_AUG)
    said = calibration_warnings(StereoCalibration(40.0, 40.0, 32.5, 17.5, 5000.0), (36, 66))
    assert len(said) == 1 and said[0].startswith("the baseline is 5000 m")
    assert src.notes[1:] == tuple(f"{tmp_path / name / 'calib.json'}: {said[0]}" for name in ("a", "b"))
    assert "fewer than 2 frames" in src.notes[0]
    assert SequenceFolderSource(tmp_path / "fine", frames=2, augment=NO_AUG).notes == ()


# ----------------------------------------------------------------------------- 7. the pool renderer's options


@pytest.mark.parametrize(("args", "error"), [
    (["--size", "64x0"], "argument --size: height and width must be in 8..8192, got 64x0 (HxW)"),
    (["--size", "abc"], "argument --size: expected HxW (height x width), e.g. 256x320, got 'abc'"),
    (["--frames", "0"], "argument --frames: must be at least 1, got 0"),
    (["--seed", "-1"], "argument --seed: must be at least 0, got -1"),
])
def test_the_pool_renderer_refuses_bad_options_in_one_line(tmp_path: Path, monkeypatch, capsys, args, error) -> None:
    from tcstereo_cli.train import pool

    tiny = ["--shards", "1", "--clips", "1", "--frames", "1", "--size", "8x8"]  # the options given later win
    monkeypatch.setattr(sys, "argv", ["pool.py", str(tmp_path / "p"), *tiny, *args])
    with pytest.raises(SystemExit) as stop:
        pool._main()
    assert stop.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == f"python -m tcstereo_cli.train.pool: error: {error}"
    assert not (tmp_path / "p").exists()


def test_the_pool_renderer_help_says_hxw_and_the_defaults(monkeypatch, capsys) -> None:
    from tcstereo_cli.train import pool

    monkeypatch.setattr(sys, "argv", ["pool.py", "--help"])
    with pytest.raises(SystemExit):
        pool._main()
    text = " ".join(capsys.readouterr().out.split())
    for said in ("--size HxW", "height x width", "(default: 256x320)", "(default: 150)", "(default: 4)",
                 "(default: 3)", "(default: 0)"):
        assert said in text, said


@pytest.mark.parametrize("where", ["afile", "afile/pool"])
def test_the_pool_renderer_says_a_file_in_the_way_in_one_line(tmp_path: Path, capsys, where: str) -> None:
    """A pool folder given as an existing file, or under one, ended in a FileExistsError or
    NotADirectoryError traceback."""
    from tcstereo_cli.train import pool

    (tmp_path / "afile").write_text("mine")
    out = tmp_path / where
    assert pool._main([str(out), "--shards", "1", "--clips", "1", "--frames", "1", "--size", "8x8"]) == 1
    said = "it is a file, not a folder" if where == "afile" else f"{tmp_path / 'afile'} is a file, not a folder"
    assert capsys.readouterr().err == f"python -m tcstereo_cli.train.pool: error: cannot write {out}: {said}\n"
    assert (tmp_path / "afile").read_text() == "mine"


def test_an_interrupted_pool_render_keeps_its_shards_and_says_so(tmp_path: Path, monkeypatch, capsys) -> None:
    from tcstereo_cli.synth import clips
    from tcstereo_cli.train import pool

    real, made = clips.make_clip_batch, []

    def second_is_interrupted(*args, **kwargs):
        if made:
            raise KeyboardInterrupt
        made.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(clips, "make_clip_batch", second_is_interrupted)
    assert pool._main([str(tmp_path / "p"), "--shards", "2", "--clips", "1", "--frames", "1", "--size", "8x8"]) == 130
    assert capsys.readouterr().err.endswith("interrupted; the shards written are kept, and the same command "
                                            "renders the rest\n")
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["pool-0000.pt"]
