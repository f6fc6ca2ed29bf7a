"""evaluate() / ``tcstereo eval`` on dataset layouts: KITTI runs and training folders, Middlebury
and ETH3D scene folders, their masks, and the refusals of what eval does not read.

Every map is a tiny ``H x W`` = 4 x 6 array (24 pixels) of constant ground truth, so each
metric below is worked out by hand from the few pixels given an error.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.evaluation import evaluate
from tcstereo_cli.io.disparity import write_disparity_png, write_pfm

H, W = 4, 6
LEFT_OUT_NOTE = "the run paired its views leaving input frames out"
#: how eval's refusal of an RGB-encoded PNG ends: Sintel's decoding, and how to turn one into a .npy
SINTEL_HOW = ("; a Sintel disparity PNG holds disparity = R * 4 + G / 2**6 + B / 2**14 px: save it as .npy, named "
              "as the PNG (b, g, r = cv2.imread(png).astype(float).transpose(2, 0, 1); numpy.save(npy, r * 4 + "
              "g / 2**6 + b / 2**14)), and pass their folder")


def full(value: float) -> np.ndarray:
    return np.full((H, W), value, dtype=np.float32)


def save_npy(path: Path, a: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, a.astype(np.float32))
    return path


def save_png(path: Path, a: np.ndarray) -> Path:
    """A uint8 mask or image as PNG."""
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), a)
    return path


def kitti_png(path: Path, d: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_disparity_png(path, d)  # every value here is a multiple of 1/256: stored exactly


def pfm(path: Path, d: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_pfm(path, d)


def make_run(out: Path, preds: dict[int, np.ndarray], names: dict[int, str] | None, *, start: int, end: int,
             stride: int = 1, n_input: int, left_index: dict[int, int] | None = None) -> Path:
    """A ``tcstereo run`` folder: ``disp/{frame}.npy`` and a run.json whose per_frame records hold
    the left and right input names (``names``; none without) and ``left_input_index``."""
    for i, p in preds.items():
        save_npy(out / "disp" / f"{i:06d}.npy", p)
    records = []
    for i in sorted(preds):
        rec: dict = {"index": i}
        if names is not None:
            rec["input"] = [names[i], names[i]]
        if left_index and i in left_index:
            rec["left_input_index"] = left_index[i]
        records.append(rec)
    (out / "run.json").write_text(json.dumps({"tool": "tcstereo", 
        "settings": {"frames": {"start": start, "end": end, "stride": stride}, "inputs": {"left": {"frames": n_input}}},
        "per_frame": records}))
    return out


def eval_cli(*args: object):
    return CliRunner().invoke(cli, ["eval", *map(str, args)])


# ----------------------------------------------------------------------------- 1: a run's frames, by input name

def test_a_kitti_run_over_image_2_is_scored_against_the_ground_truth_of_its_input_names(tmp_path: Path) -> None:
    """A run over image_2/ (000000_10, 000000_11, 000001_10, 000001_11): its frames 0 and 2 are the
    two scenes' _10 images, frames 1 and 3 have no ground truth. Frame 0 is 1 px off on the 23 valid
    pixels (EPE 1, nothing above 1 px); frame 2 is exact but for 4 px at one pixel of 24 (EPE 1/6,
    >3 px = D1 = 1/24). By frame number, frame 1 (14 px) met scene 1's 20 px: EPE 6."""
    training = tmp_path / "training"
    g0, g1 = full(10.0), full(20.0)
    g0[0, 0] = 0.0  # no ground truth
    kitti_png(training / "disp_occ_0" / "000000_10.png", g0)
    kitti_png(training / "disp_occ_0" / "000001_10.png", g1)
    n0, n1 = g0.copy(), g1.copy()
    n0[:, 0] = n1[:, 0] = 0.0  # column 0 occluded: 3 valid pixels of scene 0, 4 of scene 1
    kitti_png(training / "disp_noc_0" / "000000_10.png", n0)
    kitti_png(training / "disp_noc_0" / "000001_10.png", n1)
    p2 = full(20.0)
    p2[3, 5] = 24.0
    names = {0: "000000_10.png", 1: "000000_11.png", 2: "000001_10.png", 3: "000001_11.png"}
    out = make_run(tmp_path / "out", {0: full(11.0), 1: full(14.0), 2: p2, 3: full(0.0)}, names,
                   start=0, end=4, n_input=4)

    r = evaluate(out, training / "disp_occ_0")
    assert [(f["frame"], f["pred"].name, f["gt"].name) for f in r.frames] == [
        (0, "000000.npy", "000000_10.png"), (2, "000002.npy", "000001_10.png")]
    assert [f["all"]["epe"] for f in r.frames] == [pytest.approx(1.0), pytest.approx(1 / 6)]
    assert [f["all"]["n_valid"] for f in r.frames] == [23, 24]
    acc = r.summary["accuracy"]["all"]
    assert acc["epe"] == pytest.approx(7 / 12) and acc["n_valid"] == 47
    assert acc["bad1"] == pytest.approx(100 / 47) and acc["d1"] == pytest.approx(100 / 47)
    assert ("the run's frames are paired with the ground truth named as their left input files (run.json per_frame "
            f"input), not by frame number: frame 2 (prediction {out / 'disp' / '000002.npy'}, input 000001_10.png) "
            f"is scored against {training / 'disp_occ_0' / '000001_10.png'}") in r.notes
    assert ("2 predictions without ground truth ignored, the first: frame 1 (prediction "
            f"{out / 'disp' / '000001.npy'}, input 000000_11.png)") in r.notes
    assert not any(LEFT_OUT_NOTE in n for n in r.notes)

    # the training folder: disp_noc_0's files taken by the same names (scene 1's for frame 2)
    t = evaluate(out, training)
    assert [f["gt"].name for f in t.frames] == ["000000_10.png", "000001_10.png"]
    assert [(f["noc"]["n_valid"], f["occ"]["n_valid"]) for f in t.frames] == [(20, 3), (20, 4)]
    assert t.frames[1]["noc"]["epe"] == pytest.approx(4 / 20) and t.frames[1]["occ"]["epe"] == 0.0


def test_a_kitti_run_of_the_11_images_alone_has_no_ground_truth_to_be_scored_against(tmp_path: Path) -> None:
    """``--start 1 --stride 2`` over image_2/ runs 000000_11 and 000001_11 only: no name matched, so
    they were paired by number, run frame 1 with scene 1's 000001_10.png, and a figure came out."""
    training = tmp_path / "training"
    kitti_png(training / "disp_occ_0" / "000000_10.png", full(10.0))
    kitti_png(training / "disp_occ_0" / "000001_10.png", full(20.0))
    names = {1: "000000_11.png", 3: "000001_11.png"}
    out = make_run(tmp_path / "out", {1: full(20.0), 3: full(20.0)}, names, start=1, end=4, stride=2, n_input=4)
    with pytest.raises(InputError) as err:
        evaluate(out, training / "disp_occ_0")
    assert str(err.value) == (f"{training / 'disp_occ_0'}: no ground truth is named as the run's left inputs (the "
                              "first 000000_11.png; the ground truth's first 000000_10.png): none of its frames has "
                              "ground truth to be scored against")
    # inputs named otherwise than the ground truth (frame_0001.png and 000001.png) still pair by number, and so
    # do numbers padded otherwise (1.png) and times (1403636579763555584.png), which the refusal once took
    kitti_png(tmp_path / "gt" / "000001.png", full(20.0))
    for k, name in enumerate(("frame_0001.png", "1.png", "1403636579763555584.png")):
        other = make_run(tmp_path / f"o{k}", {1: full(20.0)}, {1: name}, start=1, end=2, n_input=2)
        assert [f["gt"].name for f in evaluate(other, tmp_path / "gt").frames] == ["000001.png"], name


def test_a_real_run_records_the_input_names_eval_pairs_by(tmp_path: Path, make_sequence) -> None:  # noqa: ANN001
    """``tcstereo run`` over KITTI-named image_2/ and image_3/ folders (4 frames of 24x32), end to end:
    the outputs of 000000_10.png and 000001_10.png (frames 0 and 2) meet disp_occ_0's two files."""
    seq = make_sequence(tmp_path / "seq", n_frames=4, height=24, width=32)
    kitti = tmp_path / "training"
    for sub, src in (("image_2", seq.left), ("image_3", seq.right)):
        (kitti / sub).mkdir(parents=True)
        for j, name in enumerate(("000000_10", "000000_11", "000001_10", "000001_11")):
            (kitti / sub / f"{name}.png").write_bytes((src / f"{j:06d}.png").read_bytes())
    for name in ("000000_10", "000001_10"):
        kitti_png(kitti / "disp_occ_0" / f"{name}.png", np.full((24, 32), float(seq.disparity), np.float32))
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["run", str(kitti / "image_2"), str(kitti / "image_3"), "-o", str(out), "--calib",
                                   str(seq.calib), "--method", "sgbm", "--max-disp", "16", "--no-video", "-q"])
    assert res.exit_code == 0, res.output
    res = eval_cli(out, "--gt", kitti, "--json")
    assert res.exit_code == 0, res.output
    frames = json.loads(res.output)["frames"]
    assert [(f["frame"], Path(f["gt"]).name) for f in frames] == [(0, "000000_10.png"), (2, "000001_10.png")]


def test_pairing_by_name_keeps_the_pairing_of_our_layout_strides_and_left_out_frames(tmp_path: Path) -> None:
    """Guards (they pass before the change too): ground truth g_k = 10 + k of 6 frames, occlusion
    masks of frame k covering its first k columns (4 k pixels)."""
    seq = tmp_path / "seq"
    for k in range(6):
        save_npy(seq / "disp" / f"{k:06d}.npy", full(10.0 + k))
        m = np.zeros((H, W), np.uint8)
        m[:, :k] = 255
        save_png(seq / "occ" / f"{k:06d}.png", m)

    # --start 1 --stride 2: frames 1, 3, 5, each 0.25 k px off
    preds = {k: full(10.0 + 1.25 * k) for k in (1, 3, 5)}
    names = {k: f"{k:06d}.png" for k in preds}
    for label, recorded in (("named", names), ("unnamed", None)):
        r = evaluate(make_run(tmp_path / label, preds, recorded, start=1, end=6, stride=2, n_input=6), seq)
        assert [(f["frame"], f["gt"].name) for f in r.frames] == [(1, "000001.npy"), (3, "000003.npy"), (5, "000005.npy")]
        assert [f["all"]["epe"] for f in r.frames] == [pytest.approx(0.25), pytest.approx(0.75), pytest.approx(1.25)]
        assert [f["occ"]["n_valid"] for f in r.frames] == [4, 12, 20]
        assert "3 ground-truth frames outside the run's frames ignored" in r.notes
        assert not any("paired with the ground truth named" in n for n in r.notes)

    # views paired leaving input frames 1, 3 and 4 out: the run's frames 0, 1, 2 are inputs 0, 2, 5
    inputs = {0: 0, 1: 2, 2: 5}
    preds = {i: full(10.5 + k) for i, k in inputs.items()}
    for label, recorded in (("left-out", {i: f"{k:06d}.png" for i, k in inputs.items()}), ("left-out-unnamed", None)):
        r = evaluate(make_run(tmp_path / label, preds, recorded, start=0, end=3, n_input=3,
                              left_index={1: 2, 2: 5}), seq)
        assert [f["gt"].name for f in r.frames] == ["000000.npy", "000002.npy", "000005.npy"]
        assert [f["all"]["epe"] for f in r.frames] == [pytest.approx(0.5)] * 3
        assert [f["occ"]["n_valid"] for f in r.frames] == [0, 8, 20]  # the masks of the inputs' frames
        assert any(LEFT_OUT_NOTE in n for n in r.notes)

    # frames of a video carry labels, not file names: paired by frame number
    preds = {k: full(10.0 + k) for k in range(3)}
    r = evaluate(make_run(tmp_path / "video", preds, {k: f"000000.mp4 frame {k}" for k in range(3)},
                          start=0, end=3, n_input=3), seq)
    assert [f["gt"].name for f in r.frames] == ["000000.npy", "000001.npy", "000002.npy"]


def kitti_run(tmp_path: Path) -> tuple[Path, Path]:
    """``(training folder, run folder)``: disp_occ_0/ and disp_noc_0/ of the scenes 000000_10 and
    000001_10 (10 px), and a run over image_2/ whose frame 2 is 000001_10.png's (paired by name)."""
    training = tmp_path / "training"
    for name in ("000000_10", "000001_10"):
        for sub in ("disp_occ_0", "disp_noc_0"):
            kitti_png(training / sub / f"{name}.png", full(10.0))
    names = {0: "000000_10.png", 1: "000000_11.png", 2: "000001_10.png", 3: "000001_11.png"}
    return training, make_run(tmp_path / "out", {i: full(10.0) for i in range(4)}, names, start=0, end=4, n_input=4)


def _frame_2(training: Path, out: Path) -> str:
    """How a message names the run's frame 2 and the two files paired by its input's name."""
    return (f"frame 2 (prediction {out / 'disp' / '000002.npy'}, input 000001_10.png, ground truth "
            f"{training / 'disp_occ_0' / '000001_10.png'})")


@pytest.mark.parametrize("fault", ["gt size", "gt format", "no noc", "noc size", "no occ", "occ size", "no prediction"])
def test_a_frame_paired_by_name_is_named_in_messages_by_its_prediction_and_its_ground_truth(
        tmp_path: Path, fault: str) -> None:
    """The run's frame 2 is scored against 000001_10.png: its frame number names neither file (it
    named frame 2 alone, or one of the two files); each message names both, and the input."""
    training, out = kitti_run(tmp_path)
    gt, occ = training, tmp_path / "occ"
    scene1 = training / "disp_occ_0" / "000001_10.png"
    noc1 = training / "disp_noc_0" / "000001_10.png"
    if fault == "gt size":
        kitti_png(scene1, np.full((H, W + 2), 10.0, np.float32))
        what = "the prediction is 6x4, the ground truth 8x4"
    elif fault == "gt format":
        save_png(scene1, np.zeros((H, W, 3), np.uint8))
        what = (f"{scene1}: an 8-bit PNG of 3 channels (as Sintel's RGB-encoded disparity) is not a disparity map "
                "eval reads: KITTI 16-bit single-channel PNG (value / 256 px), .npy or .pfm (float px)" + SINTEL_HOW)
    elif fault == "no noc":
        noc1.unlink()
        what = f"no non-occluded ground truth numbered 1 in {training / 'disp_noc_0'}"
    elif fault == "noc size":
        kitti_png(noc1, np.full((H, W + 2), 10.0, np.float32))
        what = f"{noc1}: non-occluded ground truth is 8x4, the ground truth 6x4"
    elif fault in ("no occ", "occ size"):
        gt = training / "disp_occ_0"
        save_png(occ / "000000_10.png", np.zeros((H, W), np.uint8))
        if fault == "occ size":
            save_png(occ / "000001_10.png", np.zeros((H, W + 1), np.uint8))
        what = (f"no occlusion mask numbered 1 in {occ}" if fault == "no occ"
                else f"{occ / '000001_10.png'}: occlusion mask is 7x4, the disparity maps are 6x4")
    else:
        (out / "disp" / "000002.npy").unlink()
        what = f"no prediction in {out / 'disp'} for ground truth {scene1}"
    label = "frame 2 (input 000001_10.png)" if fault == "no prediction" else _frame_2(training, out)
    with pytest.raises(InputError) as err:
        evaluate(out, gt, occ_dir=occ if occ.is_dir() else None)
    assert str(err.value) == f"{label}: {what}"
    res = eval_cli(out, "--gt", gt, *(["--occ", occ] if occ.is_dir() else []))
    assert res.exit_code == 1 and res.output == f"Error: {label}: {what}\n", res.output


def test_the_notes_on_frames_paired_by_name_name_their_files(tmp_path: Path) -> None:
    """The pairing note and the note on predictions without ground truth named frames only (frame 2,
    frame 1): now the files, the run's frame 1 being image_2/000000_11.png's."""
    training, out = kitti_run(tmp_path)
    r = evaluate(out, training)
    assert r.notes[:2] == [
        "the run's frames are paired with the ground truth named as their left input files (run.json per_frame "
        f"input), not by frame number: frame 2 (prediction {out / 'disp' / '000002.npy'}, input 000001_10.png) is "
        f"scored against {training / 'disp_occ_0' / '000001_10.png'}",
        f"2 predictions without ground truth ignored, the first: frame 1 (prediction {out / 'disp' / '000001.npy'}, "
        "input 000000_11.png)"]


# ----------------------------------------------------------------------------- 2: scene folders

def middlebury_split() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ground truth, mask0nocc, prediction): 30 px, no ground truth at (0, 0) (inf, mask 0);
    columns 0 and 1 occluded (mask 128; 7 valid pixels, 4 px off); the 16 others 0.5 px off."""
    g = full(30.0)
    g[0, 0] = np.inf
    mask = np.full((H, W), 255, np.uint8)
    mask[:, :2] = 128
    mask[0, 0] = 0
    pred = full(30.5)
    pred[:, :2] = 34.0
    return g, mask, pred


def test_a_middlebury_scene_folder_is_one_frame_of_disp0_split_by_its_mask(tmp_path: Path) -> None:
    g, mask, pred = middlebury_split()
    scene = tmp_path / "Adirondack"
    rng = np.random.default_rng(0)
    for name in ("im0.png", "im1.png"):
        save_png(scene / name, rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
    pfm(scene / "disp0.pfm", g)
    pfm(scene / "disp1.pfm", full(99.0))  # the right view's
    save_png(scene / "mask0nocc.png", mask)
    (scene / "calib.txt").write_text("cam0=[100 0 2.5; 0 100 1.5; 0 0 1]\ndoffs=0\nbaseline=100\n")
    preds = tmp_path / "pred"
    save_npy(preds / "000000.npy", pred)
    save_npy(preds / "000001.npy", full(99.0))

    r = evaluate(preds, scene)
    assert [(f["frame"], f["gt"].name) for f in r.frames] == [(0, "disp0.pfm")]
    a = r.summary["accuracy"]
    assert a["all"]["n_valid"] == 23 and a["all"]["epe"] == pytest.approx(36 / 23)
    assert a["noc"]["n_valid"] == 16 and a["noc"]["epe"] == pytest.approx(0.5) and a["noc"]["bad1"] == 0.0
    assert a["occ"]["n_valid"] == 7 and a["occ"]["epe"] == pytest.approx(4.0) and a["occ"]["d1"] == pytest.approx(100.0)
    assert r.inputs["gt"] == scene / "disp0.pfm" and r.inputs["occ"] == scene / "mask0nocc.png"
    assert f"1 prediction without ground truth ignored, the first: frame 1 (prediction {preds / '000001.npy'})" in r.notes

    # --occ given instead: its masks (column 5 occluded, 4 pixels 0.5 px off)
    m = np.zeros((H, W), np.uint8)
    m[:, 5] = 255
    save_png(tmp_path / "occ" / "000000.png", m)
    o = evaluate(preds, scene, occ_dir=tmp_path / "occ").summary["accuracy"]
    assert (o["occ"]["n_valid"], o["occ"]["epe"]) == (4, pytest.approx(0.5))
    assert (o["noc"]["n_valid"], o["noc"]["epe"]) == (19, pytest.approx(34 / 19))
    # --occ the scene folder: its mask0nocc.png, not its images
    assert evaluate(preds, scene, occ_dir=scene).summary["accuracy"] == a


def test_a_folder_of_disp0_and_disp1_alone_is_one_scene_not_two_frames(tmp_path: Path) -> None:
    """disp0.pfm beside disp1.pfm (the right view's) and nothing else was read as frames 0 and 1, and
    frame 1's prediction scored against the right view's ground truth: EPE 3.5 instead of 0."""
    scene = tmp_path / "scene"
    pfm(scene / "disp0.pfm", full(10.0))
    pfm(scene / "disp1.pfm", full(3.0))
    preds = tmp_path / "pred"
    save_npy(preds / "000000.npy", full(10.0))
    save_npy(preds / "000001.npy", full(10.0))
    r = evaluate(preds, scene)
    assert [(f["frame"], f["gt"].name) for f in r.frames] == [(0, "disp0.pfm")]
    assert r.summary["accuracy"]["all"]["epe"] == 0.0
    # with disp2.pfm beside them they are frames 0-2 of a folder of maps
    pfm(scene / "disp2.pfm", full(10.0))
    save_npy(preds / "000002.npy", full(10.0))
    assert [f["gt"].name for f in evaluate(preds, scene).frames] == ["disp0.pfm", "disp1.pfm", "disp2.pfm"]


def test_negative_ground_truth_is_said_not_scored(tmp_path: Path) -> None:
    """Ground truth stored with the other sign (as -d): its pixels were left out in silence, and an
    all-negative map was said to be "0 or non-finite everywhere"."""
    g = full(10.0)
    g[:2] = -10.0  # 12 of 24 pixels
    pfm(tmp_path / "gt" / "000006.pfm", g)
    save_npy(tmp_path / "pred" / "000006.npy", full(11.0))
    r = evaluate(tmp_path / "pred", tmp_path / "gt")
    assert r.summary["accuracy"]["all"]["n_valid"] == 12 and r.summary["accuracy"]["all"]["epe"] == 1.0
    assert (f"12 ground-truth pixels in 1 frame are negative, the first in frame 6 (ground truth "
            f"{tmp_path / 'gt' / '000006.pfm'}): not scored, as a disparity is positive (x_left - x_right): negate a "
            "map stored with the other sign to score it (a dataset's -1 for no ground truth is rightly left out)") in r.notes
    pfm(tmp_path / "gt" / "000006.pfm", -full(10.0))
    notes = evaluate(tmp_path / "pred", tmp_path / "gt").notes
    assert "no frame has a valid ground-truth pixel (0, negative or non-finite everywhere): nothing was scored" in notes


def test_predictions_named_without_a_frame_number_are_told_so(tmp_path: Path) -> None:
    """MiddEval3's disp0SGBM.pfm: "no disparity files (.png, .npy, .pfm)", though a .pfm was there."""
    pfm(tmp_path / "gt" / "disp0.pfm", full(10.0))
    pfm(tmp_path / "pred" / "disp0SGBM.pfm", full(10.0))
    result = eval_cli(tmp_path / "pred", "--gt", tmp_path / "gt")
    assert result.exit_code == 1 and result.output == (
        f"Error: {tmp_path / 'pred'}: no disparity file named by its frame number (000012.png, frame_7.npy): "
        "disp0SGBM.pfm has none; rename the maps by the frames they are of\n")
    (tmp_path / "pred" / "disp0SGBM.pfm").unlink()
    assert eval_cli(tmp_path / "pred", "--gt", tmp_path / "gt").output == (
        f"Error: {tmp_path / 'pred'}: no disparity files (.png, .npy, .pfm)\n")


def test_an_eth3d_scene_folder_and_a_folder_of_disp0gt_alone(tmp_path: Path) -> None:
    """ETH3D: 8 px, row 3 without ground truth (inf); mask0nocc 0 (occluded) on column 0 and row 3,
    255 elsewhere: 3 occluded valid pixels 2 px off, 15 non-occluded exact."""
    scene = tmp_path / "scene"
    g = full(8.0)
    g[3] = np.inf
    pfm(scene / "disp0GT.pfm", g)
    mask = np.full((H, W), 255, np.uint8)
    mask[:, 0] = 0
    mask[3] = 0
    save_png(scene / "mask0nocc.png", mask)
    save_png(scene / "im0.png", np.zeros((H, W, 3), np.uint8))
    pred = full(8.0)
    pred[:, 0] = 10.0
    save_npy(tmp_path / "pred" / "000000.npy", pred)

    a = evaluate(tmp_path / "pred", scene).summary["accuracy"]
    assert (a["all"]["n_valid"], a["all"]["epe"]) == (18, pytest.approx(1 / 3))
    assert (a["noc"]["n_valid"], a["noc"]["epe"]) == (15, 0.0)
    assert (a["occ"]["n_valid"], a["occ"]["epe"], a["occ"]["bad1"], a["occ"]["bad3"]) == (3, pytest.approx(2.0), 100.0, 0.0)

    alone = tmp_path / "alone"
    pfm(alone / "disp0GT.pfm", g)
    r = evaluate(tmp_path / "pred", alone)
    assert [f["gt"].name for f in r.frames] == ["disp0GT.pfm"] and list(r.summary["accuracy"]) == ["all"]


# ----------------------------------------------------------------------------- 3: occlusion masks

def test_occlusion_masks_named_mask0nocc_are_read_with_their_meaning_others_refused_or_noted(tmp_path: Path) -> None:
    """Ground truth 30 px everywhere; columns 0 and 1 4 px off, the rest 0.5 px off: all = (16 * 0.5
    + 8 * 4) / 24 = 5/3. Middlebury's mask: 128 on columns 0 and 1, 0 at (3, 5) (in neither region)."""
    save_npy(tmp_path / "gt" / "000000.npy", full(30.0))
    pred = full(30.5)
    pred[:, :2] = 34.0
    save_npy(tmp_path / "pred" / "000000.npy", pred)
    gt, preds = tmp_path / "gt", tmp_path / "pred"
    mb = np.full((H, W), 255, np.uint8)
    mb[:, :2] = 128
    mb[3, 5] = 0
    save_png(tmp_path / "mb" / "mask0nocc_000000.png", mb)
    a = evaluate(preds, gt, occ_dir=tmp_path / "mb").summary["accuracy"]
    assert (a["all"]["n_valid"], a["all"]["epe"]) == (24, pytest.approx(5 / 3))
    assert (a["noc"]["n_valid"], a["noc"]["epe"]) == (15, pytest.approx(0.5))
    assert (a["occ"]["n_valid"], a["occ"]["epe"]) == (8, pytest.approx(4.0))

    eth = np.full((H, W), 255, np.uint8)
    eth[:, :2] = 0  # ETH3D: 0 = occluded
    save_png(tmp_path / "eth" / "mask0nocc_000000.png", eth)
    e = evaluate(preds, gt, occ_dir=tmp_path / "eth")
    assert (e.summary["accuracy"]["noc"]["n_valid"], e.summary["accuracy"]["occ"]["n_valid"]) == (16, 8)
    assert not any("occluded (255 = occluded)" in n for n in e.notes)

    # the same masks under plain names: Middlebury's refused, ETH3D's (16 of 24 pixels occluded) noted
    save_png(tmp_path / "mb_renamed" / "000000.png", mb)
    with pytest.raises(InputError) as err:
        evaluate(preds, gt, occ_dir=tmp_path / "mb_renamed")
    assert str(err.value) == (
        f"frame 0 (prediction {preds / '000000.npy'}, ground truth {gt / '000000.npy'}): "
        f"{tmp_path / 'mb_renamed' / '000000.png'}: occlusion mask with the values 0, 128 and 255, those of a "
        "Middlebury mask0nocc.png (255 = non-occluded, 128 = occluded, 0 = no ground truth); eval reads a mask so "
        "only when named mask0nocc*.png (mask0nocc_000012.png for frame 12), any other as 255 (above 127) = "
        "occluded, below = not")
    res = eval_cli(preds, "--gt", gt, "--occ", tmp_path / "mb_renamed")
    assert res.exit_code == 1 and len(res.output.strip().splitlines()) == 1, res.output
    save_png(tmp_path / "eth_renamed" / "000000.png", eth)
    r = evaluate(preds, gt, occ_dir=tmp_path / "eth_renamed")
    assert (r.summary["accuracy"]["occ"]["n_valid"], r.summary["accuracy"]["noc"]["n_valid"]) == (16, 8)
    assert (f"the masks in {tmp_path / 'eth_renamed'} mark 66.7 % of the scored pixels occluded (255 = occluded): "
            "if they are ETH3D's or Middlebury's mask0nocc.png (255 = non-occluded) under other names, name them "
            "mask0nocc*.png (mask0nocc_000012.png for frame 12) to have them read so") in r.notes


# ----------------------------------------------------------------------------- 4: KITTI training folders, refusals

@pytest.mark.parametrize("occ_name, noc_name", [("disp_occ_0", "disp_noc_0"), ("disp_occ", "disp_noc")])
def test_a_kitti_training_folder_splits_by_its_non_occluded_maps(tmp_path: Path, occ_name: str, noc_name: str) -> None:
    """16 px, none at (0, 0): 23 valid pixels; disp_noc leaves column 5 out (4 occluded pixels, 6 px
    off); the 19 others 1.5 px off. So all = (19 * 1.5 + 4 * 6) / 23, noc = 1.5, occ = 6."""
    training = tmp_path / "training"
    g = full(16.0)
    g[0, 0] = 0.0
    n = g.copy()
    n[:, 5] = 0.0
    kitti_png(training / occ_name / "000000_10.png", g)
    kitti_png(training / noc_name / "000000_10.png", n)
    pred = full(17.5)
    pred[:, 5] = 22.0
    save_npy(tmp_path / "pred" / "000000.npy", pred)

    for gt in (training, training / occ_name):
        r = evaluate(tmp_path / "pred", gt)
        a = r.summary["accuracy"]
        assert r.frames[0]["gt"] == training / occ_name / "000000_10.png"
        assert r.inputs["noc"] == training / noc_name
        assert (a["all"]["n_valid"], a["all"]["epe"]) == (23, pytest.approx(52.5 / 23))
        assert (a["noc"]["n_valid"], a["noc"]["epe"], a["noc"]["bad1"], a["noc"]["bad3"]) == (19, pytest.approx(1.5), 100.0, 0.0)
        assert (a["occ"]["n_valid"], a["occ"]["epe"], a["occ"]["d1"]) == (4, pytest.approx(6.0), 100.0)
        # the noc row is the score against the non-occluded maps
        assert a["noc"] == evaluate(tmp_path / "pred", training / noc_name).summary["accuracy"]["all"]


def test_a_folder_without_usable_ground_truth_says_what_it_holds_and_what_eval_reads(tmp_path: Path) -> None:
    save_npy(tmp_path / "pred" / "000000.npy", full(1.0))
    depth = tmp_path / "depth_left"
    for k in range(2):
        save_npy(depth / f"{k:06d}_left_depth.npy", full(5.0))
    (depth / "readme.txt").write_text("x")
    res = eval_cli(tmp_path / "pred", "--gt", depth)
    assert res.exit_code == 1 and len(res.output.strip().splitlines()) == 1, res.output
    assert (f"{depth}: no ground-truth disparity files: it holds 2 .png/.npy/.pfm files without a frame number "
            "ending the name (e.g. 000000_left_depth.npy), depth maps by their names (TartanAir's *_left_depth.npy "
            "hold depth in metres): eval wants disparity in px, d = fx * baseline / depth; 1 other file (e.g. "
            "readme.txt); eval reads a folder of disparity maps numbered by frame (KITTI 16-bit .png holding d * 256, "
            ".npy, .pfm: 000012.npy, 000012_10.png), a tcstereo synth sequence (its disp/), a KITTI training folder "
            "(disp_occ_0/ with disp_noc_0/) or a Middlebury / ETH3D scene folder (disp0GT.pfm or disp0.pfm)") in res.output

    scenes = tmp_path / "trainingQ"  # a folder of scene folders: give one
    pfm(scenes / "Adirondack" / "disp0GT.pfm", full(3.0))
    with pytest.raises(InputError, match=r"it holds 1 folder \(Adirondack/\), Middlebury / ETH3D scenes: give one "
                                         r"scene folder \(such as .*Adirondack\); eval reads"):
        evaluate(tmp_path / "pred", scenes)


def test_an_eth3d_image_folder_names_the_scene_s_ground_truth_folder(tmp_path: Path) -> None:
    """ETH3D keeps a scene's images (two_view_training/<scene>: im0.png, im1.png, calib.txt) apart from
    its ground truth (two_view_training_gt/<scene>); its im0.png was refused as 'an 8-bit PNG ... is
    not a disparity map'."""
    save_npy(tmp_path / "pred" / "000000.npy", full(1.0))
    images = tmp_path / "eth3d" / "two_view_training" / "delivery_area_1l"
    for name in ("im0.png", "im1.png"):
        save_png(images / name, np.zeros((H, W), np.uint8))
    (images / "calib.txt").write_text("baseline=60\n")
    res = eval_cli(tmp_path / "pred", "--gt", images)
    assert res.exit_code == 1 and res.output == (
        f"Error: {images}: a stereo pair's images (im0.png, im1.png) without its ground truth (disp0GT.pfm or "
        "disp0.pfm): pass --gt the folder that holds the scene's ground truth (ETH3D's is "
        "two_view_training_gt/delivery_area_1l)\n"), res.output
    truth = tmp_path / "eth3d" / "two_view_training_gt" / "delivery_area_1l"
    pfm(truth / "disp0GT.pfm", full(1.0))
    res = eval_cli(tmp_path / "pred", "--gt", images)
    assert res.exit_code == 1 and res.output == (
        f"Error: {images}: a stereo pair's images (im0.png, im1.png) without its ground truth (disp0GT.pfm or "
        f"disp0.pfm): pass --gt {truth}, which holds it (disp0GT.pfm)\n"), res.output
    with pytest.raises(InputError, match=r"it holds 1 folder \(delivery_area_1l/\), the images of Middlebury / ETH3D "
                                         r"scenes whose ground truth is in .*two_view_training_gt: give one scene "
                                         r"folder there \(such as .*two_view_training_gt/delivery_area_1l\); eval reads"):
        evaluate(tmp_path / "pred", images.parent)
    assert evaluate(tmp_path / "pred", truth).frames[0]["all"]["epe"] == 0.0  # as the message says


def sintel_png(path: Path, d: np.ndarray) -> Path:
    """``d`` encoded as Sintel's SDK writes disparity (sintel_io.disparity_write): R = d / 4, G = d * 2**6
    and B = d * 2**14, each modulo 256 and floored."""
    rgb = np.dstack([np.floor(d / 4), np.floor((d * 2**6) % 256), np.floor((d * 2**14) % 256)]).astype(np.uint8)
    return save_png(path, rgb[:, :, ::-1])  # OpenCV writes BGR


def test_the_sintel_refusal_s_conversion_gives_back_the_disparity(tmp_path: Path) -> None:
    """The code the message gives, run on Sintel-encoded PNGs, writes .npy files eval scores exactly (to
    the encoding's 2**-14 px)."""
    d = np.linspace(0.5, 200.0, H * W).reshape(H, W).astype(np.float32)
    save_npy(tmp_path / "pred" / "frame_0001.npy", d)
    png = sintel_png(tmp_path / "disparities" / "alley_1" / "frame_0001.png", d)
    res = eval_cli(tmp_path / "pred", "--gt", png.parent)
    assert res.exit_code == 1 and res.output.endswith(SINTEL_HOW + "\n"), res.output
    code = SINTEL_HOW.split("(", 1)[1].rsplit(")", 1)[0]
    npy = tmp_path / "converted" / "frame_0001.npy"
    npy.parent.mkdir()
    exec(code, {"cv2": cv2, "numpy": np, "png": str(png), "npy": str(npy)})
    r = evaluate(tmp_path / "pred", npy.parent)
    assert r.frames[0]["all"]["epe"] < 2**-14 and r.frames[0]["all"]["n_valid"] == H * W


def test_sintel_rgb_encoded_disparity_is_refused_naming_the_formats_eval_reads(tmp_path: Path) -> None:
    save_npy(tmp_path / "pred" / "frame_0001.npy", full(1.0))
    sintel = save_png(tmp_path / "alley_1" / "frame_0001.png", np.zeros((H, W, 3), np.uint8))
    res = eval_cli(tmp_path / "pred", "--gt", tmp_path / "alley_1")
    assert res.exit_code == 1, res.output
    assert (f"{sintel}: an 8-bit PNG of 3 channels (as Sintel's RGB-encoded disparity) is not a disparity map eval "
            "reads: KITTI 16-bit single-channel PNG (value / 256 px), .npy or .pfm (float px)" + SINTEL_HOW) in res.output


def sintel_training(root: Path) -> Path:
    """A Sintel stereo training tree of two scenes of three frames: clean_left/, and disparities/ of
    RGB-encoded PNGs (``training/disparities/alley_1/frame_0001.png``)."""
    training = root / "training"
    rng = np.random.default_rng(0)
    for scene in ("alley_1", "alley_2"):
        for k in range(1, 4):
            save_png(training / "disparities" / scene / f"frame_{k:04d}.png", rng.integers(0, 256, (H, W, 3), np.uint8))
            save_png(training / "clean_left" / scene / f"frame_{k:04d}.png", rng.integers(0, 256, (H, W, 3), np.uint8))
    return training


@pytest.mark.parametrize("where", ["training", "training/disparities", "training/disparities/alley_1",
                                   "training/disparities/alley_1/frame_0001.png"])
def test_sintel_disparity_is_refused_saying_so_wherever_gt_points_into_its_training_tree(
        tmp_path: Path, where: str) -> None:
    """Only the scene folder got the hint, and only where a prediction matched its first frame; the
    tree and its disparities/ were folders 'without ground-truth files', the file 'not found', and
    a run's frames 0-2 met frame_0003.png without a prediction first."""
    training = sintel_training(tmp_path)
    for k in range(3):  # as tcstereo run numbers the outputs of frame_0001.png ... frame_0003.png
        save_npy(tmp_path / "pred" / f"{k:06d}.npy", full(1.0))
    first = training / "disparities" / "alley_1" / "frame_0001.png"
    res = eval_cli(tmp_path / "pred", "--gt", tmp_path / where)
    assert res.exit_code == 1 and res.output == (
        f"Error: {first}: an 8-bit PNG of 3 channels (as Sintel's RGB-encoded disparity) is not a disparity map eval "
        "reads: KITTI 16-bit single-channel PNG (value / 256 px), .npy or .pfm (float px)" + SINTEL_HOW + "\n"), res.output


def test_gt_given_a_disparity_file_asks_for_its_folder(tmp_path: Path) -> None:
    save_npy(tmp_path / "pred" / "000000.npy", full(1.0))
    gt = kitti_png(tmp_path / "gt" / "000000.png", full(1.0))
    with pytest.raises(InputError) as err:
        evaluate(tmp_path / "pred", gt)
    assert str(err.value) == f"{gt}: a file; --gt takes the folder of the ground truth (such as {gt.parent}, which holds it)"


# ----------------------------------------------------------------------------- 5: --max-disp

def test_max_disp_help_names_the_references_scoring() -> None:
    res = CliRunner().invoke(cli, ["eval", "--help"])
    assert res.exit_code == 0
    assert "--max-disp 192 reproduces the reference's scoring" in " ".join(res.output.split())


# ----------------------------------------------------------------------------- 7: the left-out note

def test_the_left_out_note_only_for_gaps_the_stride_does_not_explain(tmp_path: Path) -> None:
    """SceneFlow inputs 0006.png ... 0009.png (frame numbers 6-9, left_input_index recorded) with
    ground truth 0006.pfm ... 0009.pfm of 10 + k px; each prediction exact."""
    gt = tmp_path / "gt"
    for k in range(6, 10):
        pfm(gt / f"{k:04d}.pfm", full(10.0 + k))

    def scored(label: str, inputs: dict[int, int], stride: int = 1, names: bool = True):
        preds = {i: full(10.0 + k) for i, k in inputs.items()}
        recorded = {i: f"{k:04d}.png" for i, k in inputs.items()} if names else None
        out = make_run(tmp_path / label, preds, recorded, start=min(inputs), end=max(inputs) + 1, stride=stride,
                       n_input=4, left_index=inputs)
        return evaluate(out, gt)

    for r in (scored("all", {0: 6, 1: 7, 2: 8, 3: 9}), scored("unnamed", {0: 6, 1: 7, 2: 8, 3: 9}, names=False)):
        assert [(f["frame"], f["gt"].name) for f in r.frames] == [(0, "0006.pfm"), (1, "0007.pfm"), (2, "0008.pfm"),
                                                                 (3, "0009.pfm")]
        assert r.summary["accuracy"]["all"]["epe"] == 0.0
        assert not any(LEFT_OUT_NOTE in n for n in r.notes)
    strided = scored("stride", {0: 6, 2: 8}, stride=2)
    assert [f["gt"].name for f in strided.frames] == ["0006.pfm", "0008.pfm"]
    assert not any(LEFT_OUT_NOTE in n for n in strided.notes)
    gap = scored("gap", {0: 6, 1: 8, 2: 9})  # input 0007 left out when the views were paired
    assert [f["gt"].name for f in gap.frames] == ["0006.pfm", "0008.pfm", "0009.pfm"]
    assert any(LEFT_OUT_NOTE in n for n in gap.notes)
