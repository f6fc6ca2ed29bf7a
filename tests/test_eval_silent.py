"""What ``tcstereo eval`` says of what it used to do silently: predictions holding values that are
no disparity, flow without validity masks or under TartanAir's names, flow a ``--stride 2`` run
cannot use, and how dense the predictions the temporal metrics were computed on are.

On the tiny sequence of :mod:`test_evaluation` (a plane moving towards the camera, 32 x 48
pixels, ground truth d_k = 50 / (5 - 0.2 k), 3 frames).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.eval_report import write_report
from tcstereo_cli.evaluation import HOLE_RULE, evaluate
from tcstereo_cli.io.disparity import write_pfm
from tcstereo_cli.metrics import temporal_metrics
from test_evaluation import CALIB, H, W, gt_disp, make_sequence

I4 = np.eye(4)


def eval_cli(*args: object):
    return CliRunner().invoke(cli, ["eval", *map(str, args)])


# ----------------------------------------------------------------------------- 1: NaN, inf, negative

def _spoil_predictions(pred: Path) -> None:
    """Frame 1 (exact but for these): 2 NaN, 1 +inf, 1 -3 px; frame 2 as a .pfm: 1 -inf."""
    p1 = np.load(pred / "000001.npy")
    p1[0, 0] = p1[0, 1] = np.nan
    p1[0, 2] = np.inf
    p1[0, 3] = -3.0
    np.save(pred / "000001.npy", p1)
    p2 = np.load(pred / "000002.npy")
    p2[5, 5] = -np.inf
    (pred / "000002.npy").unlink()
    write_pfm(pred / "000002.pfm", p2)


def test_values_that_are_no_disparity_are_counted_in_a_note_and_scored_as_holes(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    _spoil_predictions(pred)
    r = evaluate(pred, seq)
    assert r.notes == [f"5 prediction pixels in 2 frames hold no disparity (2 NaN, 2 infinite, 1 negative), the first "
                       f"in frame 1 (prediction {pred / '000001.npy'}): they are scored as holes (disparity 0, with "
                       "their full error)"]
    # frame 1 is exact elsewhere: each of its 4 holes, the +inf one too, errs by the whole true disparity
    g1 = float(gt_disp(1)[0, 0])
    assert r.frames[1]["all"]["epe"] == pytest.approx(4 * g1 / (H * W), rel=1e-5)
    assert r.frames[1]["all"]["density"] == pytest.approx(100 * (H * W - 4) / (H * W))
    # without ground truth they are still named, as left out of the self-consistency
    r = evaluate(pred, poses=seq / "poses_tum.txt", calib=seq / "calib.json")
    assert r.notes[-1].endswith("they are taken as holes (left out of the self-consistency)")
    # the CLI prints it as one note line
    res = eval_cli(pred, "--gt", seq)
    assert res.exit_code == 0, res.output
    assert "note: 5 prediction pixels in 2 frames hold no disparity (2 NaN, 2 infinite, 1 negative)" in res.output


def test_values_that_are_no_disparity_where_there_is_no_ground_truth_are_not_said_to_be_scored(tmp_path: Path) -> None:
    """A Middlebury-like .pfm holding inf where the ground truth has none (here 3 pixels of frame 1):
    they are no holes scored with their full error, and the note counted them as such."""
    seq, pred = make_sequence(tmp_path)
    g1 = gt_disp(1)
    g1[0, :3] = 0.0  # no ground truth
    np.save(seq / "disp" / "000001.npy", g1)
    p1 = gt_disp(1)
    p1[0, :3] = np.inf
    (pred / "000001.npy").unlink()
    write_pfm(pred / "000001.pfm", p1)
    r = evaluate(pred, seq)
    assert r.frames[1]["all"]["epe"] == pytest.approx(0.0, abs=1e-6)  # nothing was scored of them
    assert r.notes == [f"3 prediction pixels in 1 frame hold no disparity (3 infinite), the first in frame 1 "
                       f"(prediction {pred / '000001.pfm'}): they lie where there is no ground truth, which the "
                       "accuracy does not score"]
    p1[5, 5] = np.inf  # and one where there is ground truth
    write_pfm(pred / "000001.pfm", p1)
    r = evaluate(pred, seq)
    assert r.frames[1]["all"]["density"] == pytest.approx(100 * (H * W - 4) / (H * W - 3))
    assert r.notes == [f"4 prediction pixels in 1 frame hold no disparity (4 infinite), the first in frame 1 "
                       f"(prediction {pred / '000001.pfm'}): the 1 with ground truth is scored as a hole (disparity 0, "
                       "with the full error), the other 3 lie where there is none, which the accuracy does not score"]


def test_a_clean_prediction_gets_no_such_note_and_report_md_states_the_hole_rule_once(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    r = evaluate(pred, seq)
    assert r.notes == []
    write_report(r, tmp_path / "report")
    report = (tmp_path / "report" / "report.md").read_text()
    assert report.count(HOLE_RULE) == 1
    assert HOLE_RULE.startswith("Holes: a pixel without a prediction (0, negative or non-finite) is scored as disparity 0")


# ----------------------------------------------------------------------------- 2: flow without masks, TartanAir names

def _flow_only(seq: Path, folder: Path, names: str = "{k:06d}.npy") -> Path:
    """The sequence's flow files copied into ``folder`` (named by ``names``), with no flow_valid/ beside."""
    folder.mkdir(parents=True)
    for k in range(2):
        shutil.copy(seq / "flow" / f"{k:06d}.npy", folder / names.format(k=k, n=k + 1))
    return folder


def test_flow_without_validity_masks_is_said_to_be_taken_as_valid(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path, with_flow=True)
    flow = _flow_only(seq, tmp_path / "other" / "flow")
    r = evaluate(pred, seq / "disp", flow_dir=flow, poses=seq / "poses_tum.txt", calib=seq / "calib.json")
    assert [p["alignment"] for p in r.pairs] == ["flow", "flow"]
    assert r.inputs["flow"] == flow and r.inputs["flow_valid"] is None and r.inputs["flow_unused"] is None
    assert r.notes == [f"no flow validity masks beside the flow (looked for {tmp_path / 'other' / 'flow_valid'}): every "
                       f"flow vector in {flow} is taken as valid"]
    # the sequence's own, with its masks: nothing to say; one mask missing: said for that pair
    assert evaluate(pred, seq).notes == []
    (seq / "flow_valid" / "000001.png").unlink()
    assert evaluate(pred, seq).notes == [
        f"1 pair aligned by flow without a validity mask in {seq / 'flow_valid'}, the first from frame 1 (prediction "
        f"{pred / '000001.npy'}, ground truth {seq / 'disp' / '000001.npy'}): every flow vector of those is taken as valid"]


def test_flow_named_the_tartanair_way_is_read_as_the_flow_from_each_frame_to_the_next(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path, with_flow=True)
    common = dict(poses=seq / "poses_tum.txt", calib=seq / "calib.json")
    numbered = evaluate(pred, seq / "disp", flow_dir=_flow_only(seq, tmp_path / "a" / "flow"), **common)
    tartan = _flow_only(seq, tmp_path / "b" / "flow", "{k:06d}_{n:06d}_flow.npy")
    np.save(tartan / "000000_000001_mask.npy", np.zeros((H, W), np.uint8))
    r = evaluate(pred, seq / "disp", flow_dir=tartan, **common)
    assert [p["alignment"] for p in r.pairs] == ["flow", "flow"]
    assert [p["all"] for p in r.pairs] == [p["all"] for p in numbered.pairs]
    assert r.notes == [f"no flow validity masks beside the flow (looked for {tmp_path / 'b' / 'flow_valid'}): every "
                       f"flow vector in {tartan} is taken as valid, and TartanAir's *_mask.npy beside it are not read"]
    # names that do not pair a frame with the next: refused, saying which names eval reads
    apart = _flow_only(seq, tmp_path / "c" / "flow", "{k:06d}_{n:06d}_flow.npy")
    (apart / "000001_000002_flow.npy").rename(apart / "000001_000003_flow.npy")
    with pytest.raises(InputError) as err:
        evaluate(pred, seq / "disp", flow_dir=apart, **common)
    assert str(err.value) == (
        f"{apart}: no flow files (.npy): it holds TartanAir-named flow of frames not one apart (000001_000003_flow.npy: "
        "frame 1 to 3); eval reads flow from frame t to t+1 as .npy [H, W, 2] named by t (000012.npy) or as TartanAir "
        "names it (000012_000013_flow.npy)")
    other = tmp_path / "d"
    other.mkdir()
    np.save(other / "flow_a.npy", np.zeros((H, W, 2), np.float32))
    with pytest.raises(InputError, match=r"d: no flow files \(\.npy\): it holds 1 \.npy file without a frame number "
                                         r"ending the name \(e\.g\. flow_a\.npy\); eval reads flow from frame t to t\+1"):
        evaluate(pred, seq / "disp", flow_dir=other, **common)


# ----------------------------------------------------------------------------- 3: a --stride 2 run

def test_a_stride_2_run_records_that_the_flow_was_not_used(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path, with_flow=True)
    out = tmp_path / "run"
    (out / "disp").mkdir(parents=True)
    for k in (0, 2):
        shutil.copy(pred / f"{k:06d}.npy", out / "disp" / f"{k:06d}.npy")
    (out / "run.json").write_text(json.dumps({"tool": "tcstereo", 
        "settings": {"frames": {"start": 0, "end": 3, "stride": 2}, "inputs": {"left": {"frames": 3}}},
        "per_frame": [{"index": 0}, {"index": 2}]}))
    r = evaluate(out, seq)
    assert [(p["frame"], p["next"], p["alignment"]) for p in r.pairs] == [(0, 2, "projection")]
    said = (f"the scored frames are not consecutive (the run's --stride 2): the flow in {seq / 'flow'}, from each frame "
            "to the next, is not used; each pair is aligned with the ground-truth disparity and the poses")
    assert said in r.notes
    doc = r.to_dict()["inputs"]
    assert doc["flow"] is None and doc["flow_valid"] is None and doc["flow_unused"] == said
    res = eval_cli(out, "--gt", seq)
    assert res.exit_code == 0 and f"note: {said}" in res.output, res.output


# ----------------------------------------------------------------------------- 4: the temporal density

def test_the_temporal_density_is_the_share_of_pixels_both_predictions_hold() -> None:
    g = np.full((H, W), 10.0)
    pred_next = g.copy()
    pred_next[4, 7] = 0.0  # a hole of t+1: its pixel's sample is no prediction
    pred_t = g.copy()
    pred_t[9, 9] = pred_t[9, 10] = np.nan  # holes of t
    r = temporal_metrics(pred_t, pred_next, g, I4, I4, CALIB)["all"]
    assert r["n_valid"] == H * W
    assert r["density"] == pytest.approx(100 * (H * W - 3) / (H * W))
    assert temporal_metrics(g, np.zeros((H, W)), g, I4, I4, CALIB)["all"]["density"] == 0.0


def test_the_temporal_results_carry_their_density_beside_the_keys_they_had(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    p0 = np.load(pred / "000000.npy")
    p0[10:14, 20:26] = 0.0  # 24 holes of frame 0, in view of frame 1
    np.save(pred / "000000.npy", p0)
    r = evaluate(pred, seq)
    (n01, d01), (n12, d12) = ((p["all"]["n_valid"], p["all"]["density"]) for p in r.pairs)
    assert d01 == pytest.approx(100 * (n01 - 24) / n01) and d12 == pytest.approx(100.0)
    pooled = r.summary["temporal"]["all"]
    assert pooled["density"] == pytest.approx(100 * (n01 + n12 - 24) / (n01 + n12))
    assert {"abs_dd", "abs_dd_gt1", "abs_dd_gt3", "relu_de", "de_gt1", "de_gt3", "de_gt5", "n_valid",
            "n_frames"} < set(pooled)
    out = tmp_path / "report"
    res = eval_cli(pred, "--gt", seq, "-o", out)
    assert res.exit_code == 0, res.output
    header = "| region | \\|Δd\\| | \\|Δd\\|>1px | \\|Δd\\|>3px | ReLU(Δe) | Δe>1px | Δe>3px | density | pixels |"
    assert header in (out / "report.md").read_text()
    assert "┃ region ┃  |Δd| ┃ |Δd|>1px ┃ |Δd|>3px ┃ ReLU(Δe) ┃ Δe>1px ┃ Δe>3px ┃ density ┃ pixels ┃" in res.output
    data = json.loads((out / "metrics.json").read_text())
    assert data["summary"]["temporal"]["all"]["density"] == pytest.approx(pooled["density"])
