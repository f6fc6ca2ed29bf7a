"""What eval says, audit 89: the per-pair plots' x-label of a strided run (``pair t, t+3``, not
``t+1``), the note on input folders that skip frame numbers (their views were not paired leaving
frames out), the pose file a run was given (taken by default as its calibration is; named where
it is gone or changed), and a depth map given as PRED (refused as its folder is).

Every sequence is a ``tcstereo synth`` one of 64x48, every run SGBM at ``--max-disp 16``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.evaluation import check_prediction_path, evaluate

AFTER_LEFT_OUT = ": each of the run's frames is scored against the ground truth of its left input frame (run.json per_frame left_input_index)"


def invoke(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An 8-frame sequence with ground truth, flow, poses and calibration."""
    root = tmp_path_factory.mktemp("a89") / "seq"
    res = invoke("synth", root, "--frames", "8", "--size", "64x48", "--no-video", "-q")
    assert res.exit_code == 0, res.output
    return root


def run(left: Path, right: Path, calib: Path, out: Path, *extra: object) -> Path:
    res = invoke("run", left, right, "--calib", calib, "--method", "sgbm", "--max-disp", "16", "--no-video", "-q",
                 "-o", out, *extra)
    assert res.exit_code == 0, res.output
    return out


def views(seq: Path, out: Path, left: tuple[int, ...], right: tuple[int, ...]) -> tuple[Path, Path]:
    """Image folders of the sequence's frames ``left`` / ``right``, named ``left_0005.png`` / ``right_0005.png``."""
    folders = []
    for name, frames in (("left", left), ("right", right)):
        folder = out / f"{name}_views"
        folder.mkdir(parents=True)
        for k in frames:
            shutil.copy(seq / name / f"{k:06d}.png", folder / f"{name}_{k:04d}.png")
        folders.append(folder)
    return folders[0], folders[1]


# ----------------------------------------------------------------------------- 1: the per-pair plots' x-label

def plotted(monkeypatch: pytest.MonkeyPatch, result: Any, out: Path) -> dict[str, Any]:
    """The figures write_report renders, by file name, kept instead of turned into PNG."""
    from tcstereo_cli import viz
    from tcstereo_cli.eval_report import write_report

    figures: list[Any] = []
    monkeypatch.setattr(viz, "figure_png", lambda fig: figures.append(fig) or b"png")
    names = [p.name for p in write_report(result, out) if p.suffix == ".png"]
    return dict(zip(names, figures))


def test_the_per_pair_plot_of_a_strided_run_says_pair_t_t_plus_its_stride(seq: Path, tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    out = run(seq / "left", seq / "right", seq / "calib.json", tmp_path / "run", "--stride", "3")
    result = evaluate(out, seq)
    assert [(p["frame"], p["next"]) for p in result.pairs] == [(0, 3), (3, 6)]
    ax = plotted(monkeypatch, result, tmp_path / "report")["per_frame_temporal.png"].axes[0]
    assert ax.get_xlabel() == "frame t (pair t, t+3)"
    # a plain run's pairs are one frame apart, as the label always said
    result = evaluate(run(seq / "left", seq / "right", seq / "calib.json", tmp_path / "plain", "--end", "3"), seq)
    ax = plotted(monkeypatch, result, tmp_path / "plain-report")["per_frame_temporal.png"].axes[0]
    assert ax.get_xlabel() == "frame t (pair t, t+1)"


def test_the_pair_label_for_pairs_of_several_steps_and_bench_s_plot_shares_it() -> None:
    from matplotlib.figure import Figure

    from tcstereo_cli.bench import _draw_temporal
    from tcstereo_cli.eval_report import pair_axis_label

    assert pair_axis_label([{"frame": 3, "next": 6}, {"frame": 6, "next": 9}]) == "frame t (pair t, t+3)"
    assert pair_axis_label([{"frame": 0, "next": 1}, {"frame": 1, "next": 3}]) == \
        "frame t (pair t and the next frame scored)"
    rows = [{"status": "ok", "label": "SGBM", "per_pair": [{"frame": 2, "next": 4, "abs_dd": 0.5},
                                                           {"frame": 4, "next": 6, "abs_dd": 0.25}]},
            {"status": "failed", "label": "other", "per_pair": [{"frame": 0, "next": 1, "abs_dd": 1.0}]}]
    ax = Figure().add_subplot()
    _draw_temporal(ax, rows, "seq")
    assert ax.get_xlabel() == "frame t (pair t, t+2)"
    rows[0]["per_pair"].append({"frame": 6, "next": 7, "abs_dd": 0.1})
    ax = Figure().add_subplot()
    _draw_temporal(ax, rows, "seq")
    assert ax.get_xlabel() == "frame t (pair t and the next frame scored)"


# ----------------------------------------------------------------------------- 2: input folders with gaps

def test_input_folders_skipping_numbers_are_said_so_not_views_paired_leaving_frames_out(seq: Path,
                                                                                       tmp_path: Path) -> None:
    """Both views numbered 1, 2, 4, 5 (frame 3 missing from both): no frame was left out pairing them."""
    left, right = views(seq, tmp_path, (1, 2, 4, 5), (1, 2, 4, 5))
    r = evaluate(run(left, right, seq / "calib.json", tmp_path / "run"), seq)
    assert [(f["frame"], f["gt"].name) for f in r.frames] == [(0, "000001.npy"), (1, "000002.npy"),
                                                             (2, "000004.npy"), (3, "000005.npy")]
    gap = "the input folders skip frame numbers, the first gap between left_0002.png and left_0004.png"
    assert f"{gap}{AFTER_LEFT_OUT}" in r.notes
    assert (f"1 pair of frames not consecutive ({gap}), the first from frame 1 to 2, aligned with the ground-truth "
            f"disparity and the poses, not the flow in {seq / 'flow'}") in r.notes
    assert not any("paired its views" in n for n in r.notes)


def test_views_paired_leaving_frames_out_are_still_said_so(seq: Path, tmp_path: Path) -> None:
    """The left view 1-5, the right 1, 2, 4, 5: its frame 3 had no partner and was left out."""
    left, right = views(seq, tmp_path, (1, 2, 3, 4, 5), (1, 2, 4, 5))
    r = evaluate(run(left, right, seq / "calib.json", tmp_path / "run"), seq)
    assert [f["gt"].name for f in r.frames] == ["000001.npy", "000002.npy", "000004.npy", "000005.npy"]
    paired = "the run paired its views leaving input frames out"
    assert f"{paired}{AFTER_LEFT_OUT}" in r.notes
    assert (f"1 pair of frames not consecutive ({paired}), the first from frame 1 to 2, aligned with the "
            f"ground-truth disparity and the poses, not the flow in {seq / 'flow'}") in r.notes
    assert not any("skip frame numbers" in n for n in r.notes)


# ----------------------------------------------------------------------------- 3: the pose file the run used

@pytest.fixture
def posed_run(seq: Path, tmp_path: Path) -> tuple[Path, Path]:
    """``(run, its pose file)``: the first 4 frames run with a copy of the sequence's poses."""
    poses = tmp_path / "poses" / "traj_tum.txt"
    poses.parent.mkdir()
    shutil.copy(seq / "poses_tum.txt", poses)
    out = run(seq / "left", seq / "right", seq / "calib.json", tmp_path / "run", "--end", "4", "--poses", poses)
    return out, poses.resolve()


def test_the_pose_file_the_run_used_is_taken_when_none_is_given(seq: Path, posed_run: tuple[Path, Path]) -> None:
    out, poses = posed_run
    r = evaluate(out, seq / "disp")  # a folder of disparity maps: no sequence's poses
    assert (f"the poses are {poses}, the pose file the run used (run.json settings.poses, unchanged since, by the "
            "sha256 it records); pass --poses FILE for others") in r.notes
    assert r.inputs["poses"] == str(poses) and len(r.pairs) == 3
    given = evaluate(out, seq / "disp", poses=poses)
    assert r.summary["temporal"] == given.summary["temporal"]
    assert not any("the pose file the run used" in n for n in given.notes)
    res = invoke("eval", out, "--gt", seq / "disp")
    assert res.exit_code == 0, res.output
    assert f"note: the poses are {poses}, the pose file the run used" in res.output
    assert "temporal metrics skipped" not in res.output
    # a run recorded without the file's sha256: taken, saying it could not be checked
    record = json.loads((out / "run.json").read_text())
    del record["settings"]["poses"]["sha256"]
    (out / "run.json").write_text(json.dumps(record))
    assert (f"the poses are {poses}, the pose file the run used (run.json settings.poses, which records no sha256 of "
            "it: whether it changed since is not known); pass --poses FILE for others") in evaluate(out, seq / "disp").notes


def test_the_pose_file_the_run_used_changed_since_or_gone_is_named_not_taken(
        seq: Path, posed_run: tuple[Path, Path]) -> None:
    out, poses = posed_run
    skipped = f"temporal metrics skipped: they need poses (the calibration is {out / 'run.json'}): pass --poses FILE"
    poses.write_text("# the same poses, another file\n" + poses.read_text())
    r = evaluate(out, seq / "disp")
    assert (f"{skipped} (the run used {poses}, which has changed since, its sha256 not the one run.json settings.poses "
            "records; give it to use it as it is now)") in r.notes
    assert r.pairs == [] and not any(n.startswith("the poses are") for n in r.notes)
    assert len(evaluate(out, seq / "disp", poses=poses).pairs) == 3  # given, it is taken as it is now
    poses.unlink()
    r = evaluate(out, seq / "disp")
    assert f"{skipped} (the run used {poses}, which is gone)" in r.notes


# ----------------------------------------------------------------------------- 4: a depth map as PRED

def test_a_depth_map_given_as_pred_is_refused_as_its_folder_is(seq: Path, tmp_path: Path) -> None:
    from tcstereo_cli.io.disparity import depth_folder_refusal

    out = run(seq / "left", seq / "right", seq / "calib.json", tmp_path / "run", "--end", "2", "--depth")
    for folder in (out / "depth", seq / "depth"):
        said = depth_folder_refusal(folder)
        assert said is not None
        with pytest.raises(InputError) as err:
            check_prediction_path(folder / "000000.npy")
        assert str(err.value) == said
    res = invoke("eval", out / "depth" / "000000.npy", "--gt", seq)
    assert res.exit_code == 1
    assert res.output == (f"Error: {out / 'depth'}: the depth maps of the run {out} (.npy metres, .png millimetres), "
                          f"not disparity; its disparity maps are in {out / 'disp'} (or give the run folder {out})\n")
    with pytest.raises(InputError) as err:  # a disparity map is still told its folder
        check_prediction_path(out / "disp" / "000000.png")
    assert str(err.value).endswith(f"(such as {out / 'disp'}, which holds it)")


def test_a_sequence_root_is_known_by_the_one_rule_of_io_disparity(seq: Path, tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """--gt takes a sequence root by :func:`~tcstereo_cli.io.disparity.sequence_disparity_folder`, the rule
    export-video and the depth refusal use too."""
    import tcstereo_cli.evaluation as evaluation
    from tcstereo_cli.io.disparity import sequence_disparity_folder

    asked: list[Path] = []
    monkeypatch.setattr(evaluation, "sequence_disparity_folder",
                        lambda root: asked.append(Path(root)) or sequence_disparity_folder(root))
    r = evaluate(seq / "disp", seq)
    assert asked == [seq] and r.inputs["gt"] == seq / "disp" and r.inputs["poses"] == str(seq / "poses_tum.txt")
