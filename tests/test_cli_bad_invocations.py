"""Command lines a CLI audit found mishandled: each is refused in one line with the exit status of
its kind (2 for an option's value or a combination of options, 1 for what needs the inputs), before
anything is written; or, where the command is right, its output says so."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from tcstereo_cli.cli.main import cli


def _invoke(*args: str) -> Result:
    return CliRunner().invoke(cli, list(args), prog_name="tcstereo")


def _error_line(res: Result) -> str:
    """The one ``Error:`` line of a refused command (and no traceback)."""
    lines = [line for line in res.output.splitlines() if line.startswith("Error")]
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    return lines[0]


@pytest.fixture
def cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty current folder: what a command given an empty path wrote lands here."""
    folder = tmp_path / "cwd"
    folder.mkdir()
    monkeypatch.chdir(folder)
    return folder


# ----------------------------------------------------------------------------- train --seed

@pytest.mark.parametrize("seed", ["-1", "99999999999999999999", str(2**64)])
def test_train_refuses_a_seed_out_of_range_before_it_writes(seed: str, tmp_path: Path) -> None:
    """-1 crashed with a 49-line traceback (numpy's 'expected non-negative integer') and left config.json,
    log.jsonl and train.csv in --out; 99999999999999999999 overflowed torch.manual_seed."""
    out = tmp_path / "trs3"
    res = _invoke("train", "--out", str(out), "--steps", "1", "--batch", "1", "--frames", "1", "--crop", "64x96",
                  "--val-presets", "none", "--seed", seed, "-q")
    assert res.exit_code == 2, res.output
    assert _error_line(res).startswith(f"Error: Invalid value for '--seed': {seed} is not in the range "
                                       "0<=x<=18446744073709551615.")
    assert not out.exists()


def test_the_seed_range_is_synth_s_and_its_largest_seeds_torch() -> None:
    import torch

    from tcstereo_cli.cli.options import MAX_SEED
    from tcstereo_cli.cli.synth import command as synth
    from tcstereo_cli.cli.train import command as train

    def seed_range(command: object) -> tuple[int, int]:
        (param,) = [p for p in command.params if p.name == "seed"]  # type: ignore[attr-defined]
        return param.type.min, param.type.max

    assert seed_range(train) == seed_range(synth) == (0, MAX_SEED) == (0, 2**64 - 1)
    torch.manual_seed(MAX_SEED)  # what training seeds torch with (numpy's SeedSequence takes any size)
    with pytest.raises((ValueError, OverflowError, RuntimeError)):
        torch.manual_seed(MAX_SEED + 1)


# ----------------------------------------------------------------------------- run: option values

def test_run_bounds_block_size_where_opencv_s_costs_hold_it(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """9461 crashed (P2 = 96 * 9461^2 does not fit a C int); from 19 up P2 wraps round OpenCV's 16-bit
    costs and every map came out empty, blamed on swapped views; 4 exited 1, 0 exited 2."""
    s = stereo_sequence
    base = ["run", str(s.left), str(s.right), "--calib", str(s.calib), "--method", "sgbm", "--no-video", "-q"]
    for value, said in (("9461", "9461 is not in the range 1<=x<=17."), ("19", "19 is not in the range 1<=x<=17."),
                        ("255", "255 is not in the range 1<=x<=17."),
                        ("4", "must be odd, 1 to 17 (OpenCV's 16-bit costs overflow above), got 4")):
        out = tmp_path / f"b{value}"
        res = _invoke(*base, "-o", str(out), "--block-size", value)
        assert res.exit_code == 2, (value, res.output)
        assert _error_line(res).startswith(f"Error: Invalid value for '--block-size': {said}"), res.output
        assert not out.exists()
    out = tmp_path / "b17"  # the largest still matches, on 48-row frames too
    res = _invoke(*base, "-o", str(out), "--block-size", "17", "--max-disp", "16", "--format", "npy")
    assert res.exit_code == 0, res.output
    assert (np.load(out / "disp" / "000001.npy") > 0).mean() > 0.2


def test_opencv_sgbm_finds_nothing_once_p2_overflows_its_16_bit_costs() -> None:
    """Why 17 is the largest --block-size: at 19, P2 = 32 * 3 * 19^2 = 34,656 > 32,767."""
    import cv2

    rng = np.random.default_rng(0)
    texture = rng.integers(0, 256, (96, 160 + 8, 3), dtype=np.uint8)
    left, right = np.ascontiguousarray(texture[:, :160]), np.ascontiguousarray(texture[:, 8:168])

    def valid(block: int) -> float:
        sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=32, blockSize=block, P1=8 * 3 * block**2,
                                     P2=32 * 3 * block**2, uniquenessRatio=10, disp12MaxDiff=1)
        return float((sgbm.compute(left, right) > 0).mean())

    assert valid(17) > 0.3 and valid(19) == 0.0


@pytest.mark.parametrize(("option", "value", "said"), [
    ("--net-scale", "foo", "expected 'auto' or a factor > 0, got 'foo'"),
    ("--preset", "nope", "unknown preset 'nope'; choose from official, fast, "),
    ("--iters", "99999999999999999999", "99999999999999999999 is not in the range 1<=x<=100."),
])
def test_run_option_values_are_usage_errors(option: str, value: str, said: str, tmp_path: Path,
                                            stereo_sequence) -> None:  # noqa: ANN001
    """--net-scale foo and --preset nope exited 1 (found by the method), while --ply-step x and train
    --preset nope exit 2; --iters 99999999999999999999 was accepted."""
    s = stereo_sequence
    out = tmp_path / "o"
    res = _invoke("run", str(s.left), str(s.right), "--calib", str(s.calib), "-o", str(out), "--method", "sgbm",
                  option, value, "-q")  # the option's value is refused before its method is asked
    assert res.exit_code == 2, res.output
    assert _error_line(res).startswith(f"Error: Invalid value for '{option}': {said}"), res.output
    assert not out.exists()


def test_run_refuses_a_colour_map_with_no_video(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """It exited 0 ignoring --colormap, while --ply-step without --ply is refused."""
    s = stereo_sequence
    out = tmp_path / "o"
    res = _invoke("run", str(s.left), str(s.right), "--calib", str(s.calib), "--method", "sgbm", "-o", str(out),
                  "--colormap", "kitti", "--no-video", "-q")
    assert res.exit_code == 2, res.output
    assert _error_line(res) == ("Error: --colormap kitti is for the preview video; --no-video writes none "
                                "(see 'tcstereo run --help')")
    assert not out.exists()


def test_an_unquoted_glob_is_told_to_be_quoted(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """The shell's expansion of seq/left/*.png seq/right/*.png gave only 'Got unexpected extra arguments (...)'."""
    s = stereo_sequence
    lefts, rights = sorted(map(str, s.left.glob("*.png"))), sorted(map(str, s.right.glob("*.png")))
    res = _invoke("run", *lefts, *rights, "--calib", str(s.calib), "-o", str(tmp_path / "o"))
    assert res.exit_code == 2, res.output
    assert _error_line(res) == (
        "Error: Got unexpected extra arguments: the shell expanded an unquoted pattern into its files "
        f"({lefts[0]}, {lefts[1]}, ...); quote the pattern, as in \"{s.left / '*.png'}\" \"{s.right / '*.png'}\" "
        "(see 'tcstereo run --help')")
    res = _invoke("run", "a", "b", "c")  # not a glob's files: click's own words
    assert _error_line(res) == "Error: Got unexpected extra argument (c) (see 'tcstereo run --help')"


# ----------------------------------------------------------------------------- empty paths

#: small settings throughout: the command lines run as they are where nothing refuses them
_TRAIN = ("--steps", "1", "--batch", "1", "--frames", "1", "--crop", "64x96", "--val-presets", "none")
_BENCH = ("--methods", "sgbm", "--quick", "--frames", "2", "--size", "32x16")
_RUN = ("run", "{seq}/left", "{seq}/right", "--calib", "{seq}/calib.json", "--method", "sgbm", "-q")
#: (command line, with {seq} for the sequence folder; what the refusal names)
EMPTY_PATHS = [
    ((*_RUN, "-o", ""), "'-o' / '--out': empty path; the current folder is ."),
    (("run", "", "{seq}/right", "--calib", "{seq}/calib.json", "--method", "sgbm"), "'LEFT': empty path"),
    (("run", "{seq}/left", "", "--calib", "{seq}/calib.json", "--method", "sgbm"), "'[RIGHT]': empty path"),
    (("run", "{seq}/left", "{seq}/right", "--calib", "", "--method", "sgbm"), "'--calib': empty path"),
    ((*_RUN, "-o", "x", "--poses", ""), "'--poses': empty path"),
    (("run", "{seq}/left", "{seq}/right", "--method", "tcstereo", "-o", "x", "--weights", ""), "'--weights': empty path"),
    (("synth", "", "--frames", "1", "--size", "32x24", "--no-video"), "'OUT': empty path; the current folder is ."),
    (("train", "--out", "", *_TRAIN), "'--out': empty path; the current folder is ."),
    (("train", "--out", "t", *_TRAIN, "--init", ""), "'--init': empty path"),
    (("bench", "-o", "", *_BENCH), "'-o' / '--out': empty path; the current folder is ."),
    (("bench", "-o", "b", "--no-synth", "--data", ""), "'--data': empty path; the current folder is ."),
    (("bench", "-o", "b", "--methods", "tcstereo", "--weights", ""), "'--weights': empty path"),
    (("export-video", "", "-o", "v.mp4"), "'DISP_DIR': empty path"),
    (("export-video", "{seq}/disp", "-o", ""), "'-o' / '--out': empty path"),
    (("export-video", "{seq}/disp", "-o", "v.mp4", "--left", ""), "'--left': empty path"),
    (("export-video", "{seq}/disp", "-o", "v.mp4", "--gt", ""), "'--gt': empty path; the current folder is ."),
    (("fuse", "", "-o", "c.ply"), "'INPUTS...': empty path"),
    (("fuse", "a.ply", "-o", ""), "'-o' / '--out': empty path"),
]


@pytest.mark.parametrize(("line", "said"), EMPTY_PATHS, ids=[" ".join(a).replace("{seq}/", "") for a, _ in EMPTY_PATHS])
def test_an_empty_path_is_refused_naming_the_option(line: tuple[str, ...], said: str, cwd: Path,
                                                    stereo_sequence) -> None:  # noqa: ANN001
    """-o '' wrote disp/, run.json and report.md into the current folder (so did synth ''), and
    --calib '' said '.: calibration path is not a file'."""
    seq = stereo_sequence.root
    (seq / "disp").mkdir()
    np.save(seq / "disp" / "000000.npy", np.ones((48, 64), np.float32))
    args = [a.format(seq=seq) for a in line]
    res = _invoke(*args)
    assert res.exit_code == 2, res.output
    assert _error_line(res).startswith(f"Error: Invalid value for {said} (see 'tcstereo {args[0]} --help')"), res.output
    assert os.listdir(cwd) == []


# ----------------------------------------------------------------------------- bench's folder

def _bench(out: Path, *extra: str) -> Result:
    return _invoke("bench", "-o", str(out), "--methods", "sgbm", "--quick", "--frames", "2", "--size", "32x16",
                   "-q", *extra)


def test_bench_refuses_a_folder_of_the_user_s_and_a_dataset_before_it_writes(tmp_path: Path,
                                                                              make_sequence) -> None:  # noqa: ANN001
    """It replaced a user's results.md, results.json and plots/accuracy_vs_time.png (exit 0), and wrote
    results, plots, runs and data into a sequence folder."""
    bx = tmp_path / "bx"
    (bx / "plots").mkdir(parents=True)
    files = {bx / "results.md": b"mine", bx / "results.json": b'{"a": 1}', bx / "plots" / "accuracy_vs_time.png": b"png"}
    for path, data in files.items():
        path.write_bytes(data)
    res = _bench(bx)
    assert res.exit_code == 1, res.output
    assert _error_line(res) == (f"Error: {bx}: holds plots, results.json, results.md but no results of tcstereo "
                                "bench (its results.json is not one tcstereo bench wrote); a bench would write over "
                                "them: move them, or choose another -o")
    assert {p: p.read_bytes() for p in files} == files and sorted(os.listdir(bx)) == ["plots", "results.json",
                                                                                       "results.md"]
    seq = make_sequence(tmp_path / "seq").root
    before = sorted(os.listdir(seq))
    res = _bench(seq)
    assert res.exit_code == 1, res.output
    assert _error_line(res) == (f"Error: {seq}: holds calib.json, left, poses_kitti.txt, poses_tum.txt and 1 more, "
                                "which tcstereo bench did not write (no results.json); a bench writes into a new or "
                                "empty folder, or one a bench wrote: choose another -o")
    assert sorted(os.listdir(seq)) == before


def test_bench_refuses_a_foreign_run_folder_before_it_generates_a_sequence(tmp_path: Path) -> None:
    """OUT/runs/synth-easy/sgbm/notes.txt was refused only once both synthetic sequences were
    generated (minutes at 640x480), leaving OUT/data/."""
    out = tmp_path / "by"
    mine = out / "runs" / "synth-easy" / "sgbm"
    mine.mkdir(parents=True)
    (mine / "notes.txt").write_text("mine")
    (out / "results.json").write_text(json.dumps({"tool": "tcstereo bench", "results": []}))  # a bench's folder
    res = _bench(out)
    assert res.exit_code == 1, res.output
    assert _error_line(res) == (f"Error: {mine}: holds files tcstereo bench did not write (no bench_job.json); "
                                "move them, or choose another -o")
    assert not (out / "data").exists() and (mine / "notes.txt").read_text() == "mine"


def test_a_bench_stopped_while_it_generates_leaves_a_folder_the_next_takes(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Stopped before its first run, a bench must leave its record: else its data/ is a folder no
    bench wrote, for the next one."""
    import tcstereo_cli.bench as bench

    def stopped(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("tcstereo_cli.synth.sequence.write_sequence", stopped)
    out = tmp_path / "out"
    res = _bench(out)
    assert res.exit_code == 130, res.output
    assert json.loads((out / bench.PENDING_RECORD).read_text())["tool"] == "tcstereo bench"
    bench.check_out_dir(out)  # the next bench may write there


def test_bench_bounds_frames(tmp_path: Path) -> None:
    """--frames 99999999999999999999 gave a traceback and left an empty OUT/data/."""
    out = tmp_path / "Hb"
    res = _invoke("bench", "-o", str(out), "--frames", "99999999999999999999", "--quick")
    assert res.exit_code == 2, res.output
    assert _error_line(res).startswith("Error: Invalid value for '--frames': 99999999999999999999 is not in the "
                                       "range 1<=x<=1000000.")
    assert not out.exists()


# ----------------------------------------------------------------------------- synth

def test_synth_keeps_its_summary_under_quiet_and_bounds_frames(tmp_path: Path) -> None:
    """-q dropped the 'wrote N frames ... to OUT' line that run, fuse, train and bench keep; --frames
    1000000000000 gave numpy's MemoryError traceback."""
    out = tmp_path / "s"
    res = _invoke("synth", str(out), "--frames", "1", "--size", "32x24", "--no-video", "-q")
    assert res.exit_code == 0, res.output
    assert res.output.startswith(f"wrote 1 frame 32x24 to {out} in ") and len(res.output.splitlines()) == 1
    res = _invoke("synth", str(tmp_path / "s2"), "--frames", "1000000000000")
    assert res.exit_code == 2, res.output
    assert _error_line(res).startswith("Error: Invalid value for '--frames': 1000000000000 is not in the range "
                                       "1<=x<=1000000.")
    assert not (tmp_path / "s2").exists()


# ----------------------------------------------------------------------------- export-video

def _disp_folder(folder: Path) -> Path:
    folder.mkdir(parents=True)
    for i in range(2):
        np.save(folder / f"{i:06d}.npy", np.full((16, 32), 4.0 + i, np.float32))
    return folder


def test_export_video_refuses_a_left_input_it_would_not_show(tmp_path: Path) -> None:
    """--left f/nonexist --layout disp exited 0, ignoring --left."""
    disp = _disp_folder(tmp_path / "disp")
    out = tmp_path / "R03.mp4"
    res = _invoke("export-video", str(disp), "-o", str(out), "--left", str(tmp_path / "nonexist"), "--layout", "disp")
    assert res.exit_code == 2, res.output
    assert _error_line(res) == (f"Error: --left {tmp_path / 'nonexist'} shows frames beside the disparity, and "
                                "--layout disp shows the disparity only: give one of them "
                                "(see 'tcstereo export-video --help')")
    assert not out.exists()
    res = _invoke("export-video", str(disp), "-o", str(out), "--left", str(tmp_path / "nonexist"))
    assert res.exit_code == 1 and _error_line(res) == f"Error: {tmp_path / 'nonexist'}: no such file or folder"
    assert not out.exists()


def test_export_video_of_a_file_suggests_only_a_folder_of_maps(tmp_path: Path) -> None:
    """A video in a folder of no maps was answered '... (such as f)'."""
    f = tmp_path / "f"
    f.mkdir()
    (f / "video.mp4").write_bytes(b"\0" * 64)
    res = _invoke("export-video", str(f / "video.mp4"), "-o", str(tmp_path / "v.mp4"))
    assert res.exit_code == 1, res.output
    assert _error_line(res) == (f"Error: {f / 'video.mp4'}: a file, where a folder of disparity files (.png, .npy, "
                                ".pfm, numbered by frame) or a tcstereo run folder is needed")
    disp = _disp_folder(tmp_path / "disp")
    res = _invoke("export-video", str(disp / "000000.npy"), "-o", str(tmp_path / "v.mp4"))
    assert res.exit_code == 1 and _error_line(res).endswith(f"is needed (such as {disp})"), res.output
    run = tmp_path / "run"  # a run's own video: the run is what export-video takes
    (run / "disp").mkdir(parents=True)
    (run / "run.json").write_text('{"tool": "tcstereo"}')
    (run / "disparity.mp4").write_bytes(b"\0" * 64)
    res = _invoke("export-video", str(run / "disparity.mp4"), "-o", str(tmp_path / "v.mp4"))
    assert res.exit_code == 1 and _error_line(res).endswith(f"is needed (such as {run})"), res.output


# ----------------------------------------------------------------------------- fuse

@pytest.mark.parametrize("name,data", [("binary.bin", bytes(range(256)) * 4), ("empty.ply", b""),
                                       ("video.mp4", b"\0\0\0\x18ftypmp42" + b"\0" * 64)])
def test_fuse_says_a_file_is_no_cloud_before_it_counts_them(name: str, data: bytes, tmp_path: Path) -> None:
    """'--min-frames 2 but only 1 point cloud given' hid 'not a PLY file' (shown only with --min-frames 1)."""
    path = tmp_path / name
    path.write_bytes(data)
    res = _invoke("fuse", str(path), "-o", str(tmp_path / "c.ply"))
    assert res.exit_code == 1, res.output
    assert _error_line(res) == f"Error: {path}: not a PLY file (no 'ply' ... 'end_header' header)"
    assert not (tmp_path / "c.ply").exists()


def test_the_python_api_refuses_a_block_the_cli_refuses():
    """``create_method("sgbm", block_size=19)`` ran: OpenCV's 16-bit costs wrap above 17, and every map came out
    empty (9461 raised a C-int overflow). The limit is the method's; the option's range is read from it."""
    from tcstereo_cli.errors import InputError
    from tcstereo_cli.methods.registry import create_method
    from tcstereo_cli.methods.sgbm import MAX_BLOCK_SIZE

    assert MAX_BLOCK_SIZE == 17 and create_method("sgbm", block_size=17).block_size == 17
    for bad in (19, 9461):
        with pytest.raises(InputError, match=f"block_size must be odd, 1 to 17 .*got {bad}$"):
            create_method("sgbm", block_size=bad)


def test_info_weights_and_val_frames_and_a_file_given_as_frames(tmp_path):
    """``info --weights ''`` looked for weights at '.', ``train --val-frames 99999999999999999999`` gave a
    traceback from np.linspace, and a video given as a frame folder was told to use its folder, which holds none."""
    from tcstereo_cli.errors import InputError
    from tcstereo_cli.io.disparity import list_frame_files

    result = CliRunner().invoke(cli, ["info", "--weights", ""])
    assert result.exit_code == 2 and "empty path" in result.output
    result = CliRunner().invoke(cli, ["train", "--out", str(tmp_path / "t"), "--steps", "1",
                                      "--val-frames", "99999999999999999999"])
    assert result.exit_code == 2 and "--val-frames" in result.output and not (tmp_path / "t").exists()
    video = tmp_path / "f" / "video.mp4"
    video.parent.mkdir()
    video.write_bytes(b"x")
    with pytest.raises(InputError, match=f"^{re.escape(str(video))}: a file, where a folder of frame files is needed$"):
        list_frame_files(video)
    (tmp_path / "f" / "000000.png").write_bytes(b"x")
    with pytest.raises(InputError, match=re.escape(f"is needed (such as {video.parent})")):
        list_frame_files(video)
    run = tmp_path / "run"
    (run / "disp").mkdir(parents=True)
    (run / "disp" / "000000.png").write_bytes(b"x")
    (run / "disparity.mp4").write_bytes(b"x")
    with pytest.raises(InputError, match=re.escape(f"is needed (such as {run})")):  # a run's own video
        list_frame_files(run / "disparity.mp4")
