"""Audit 96: what ``tcstereo eval`` says first, and in what words.

* ground truth of another sequence (another frame size) is refused as that, naming the prediction and
  the ground truth of the first frame scored, before its pose file is matched to the run's frames
  (which said "3 poses for 5 frames of the run") or its calibration fitted to the predictions' size;
* the refusal of an ``-o`` folder holding a file eval did not write agrees in number with the files;
* ``eval --help`` says what eval's ``--calib`` takes, not what ``tcstereo run``'s does.

On the tiny sequence of :mod:`test_evaluation` (3 frames of 48 x 32, its poses_tum.txt and
calib.json) and fake prediction folders of another size.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.evaluation import evaluate
from tcstereo_cli.io.poses import Trajectory, write_tum
from test_eval_layouts import make_run
from test_evaluation import N, make_sequence, poses

#: the fake predictions' frame size, another than the sequence's 48 x 32
SMALL = (16, 24)


def _mismatch(pred: Path, seq: Path) -> str:
    """How eval refuses frame 0 of ``pred`` (a ``SMALL`` prediction) scored against ``seq``'s ground truth."""
    return (f"frame 0 (prediction {pred / '000000.npy'}, ground truth {seq / 'disp' / '000000.npy'}): "
            "the prediction is 24x16, the ground truth 48x32")


def test_ground_truth_of_another_size_is_said_before_its_poses_fail_to_fit_the_run(tmp_path: Path) -> None:
    """A run of 5 frames of another size scored against the 3-frame sequence: its 3 poses fit none of
    the run's frames, which was said instead of the size that tells the sequences apart."""
    seq, _ = make_sequence(tmp_path)
    out = make_run(tmp_path / "out", {i: np.full(SMALL, 10.0, np.float32) for i in range(5)}, None,
                   start=0, end=5, n_input=5)
    with pytest.raises(InputError) as err:
        evaluate(out, seq)
    assert str(err.value) == _mismatch(out / "disp", seq)
    res = CliRunner().invoke(cli, ["eval", str(out), "--gt", str(seq)])
    assert res.exit_code == 1 and res.output == f"Error: {_mismatch(out / 'disp', seq)}\n"
    # the size matching, the same poses are still refused for the run's 5 frames
    same = make_run(tmp_path / "same", {i: np.full((32, 48), 10.0, np.float32) for i in range(5)}, None,
                    start=0, end=5, n_input=5)
    with pytest.raises(InputError, match=rf"poses_tum.txt: {N} poses for 5 frames of the run in "):
        evaluate(same, seq)


def test_ground_truth_of_another_size_is_said_before_the_poses_or_the_calibration_given(tmp_path: Path) -> None:
    """A plain folder of predictions without frame times, poses of another length given: refused for
    the size; and the sequence's calibration, stated for 48x32 frames, is not refused first for the
    predictions' other aspect ratio."""
    seq, _ = make_sequence(tmp_path)
    pred = tmp_path / "small"
    pred.mkdir()
    for i in range(5):
        np.save(pred / f"{i:06d}.npy", np.full(SMALL, 10.0, np.float32))
    four = tmp_path / "four_tum.txt"  # one pose for neither each prediction nor each ground-truth frame
    write_tum(four, Trajectory(poses(4), np.arange(4, dtype=np.float64)))
    with pytest.raises(InputError) as err:  # was: "four_tum.txt: 4 poses for 5 frames, and small has no frame times"
        evaluate(pred, seq, poses=four, calib=seq / "calib.json")
    assert str(err.value) == _mismatch(pred, seq)
    stated = json.loads((seq / "calib.json").read_text()) | {"image_width": 48, "image_height": 32}
    (seq / "calib.json").write_text(json.dumps(stated))
    square = tmp_path / "square"
    square.mkdir()
    for i in range(N):
        np.save(square / f"{i:06d}.npy", np.full((16, 16), 10.0, np.float32))
    with pytest.raises(InputError) as err:  # was: "calib.json: the calibration is for 48x32 frames, these are 16x16"
        evaluate(square, seq)
    assert str(err.value) == (f"frame 0 (prediction {square / '000000.npy'}, ground truth {seq / 'disp' / '000000.npy'}): "
                              "the prediction is 16x16, the ground truth 48x32")


@pytest.mark.parametrize(("names", "pronoun"), [(("report.md",), "it"), (("metrics.json", "report.md"), "them")])
def test_the_refusal_of_files_eval_did_not_write_agrees_in_number(tmp_path: Path, names: tuple[str, ...],
                                                                   pronoun: str) -> None:
    seq, pred = make_sequence(tmp_path)
    mine = tmp_path / "myrep"
    mine.mkdir()
    for name in names:
        (mine / name).write_text("{}" if name.endswith(".json") else "my notes")
    why = "its metrics.json does not say \"tool\": \"tcstereo eval\"" if "metrics.json" in names else "no metrics.json"
    res = CliRunner().invoke(cli, ["eval", str(pred), "--gt", str(seq), "-o", str(mine)])
    assert res.exit_code == 1
    assert res.output == (f"Error: {mine}: holds {', '.join(names)}, which tcstereo eval did not write ({why}); "
                          f"move {pronoun}, or choose another -o\n")


def test_eval_help_says_what_its_calib_takes() -> None:
    res = CliRunner().invoke(cli, ["eval", "--help"])
    assert res.exit_code == 0
    text = " ".join(res.output.split())  # click wraps the help
    assert "tcstereo run also takes" not in text
    assert "An unrectified rig (K1 D1 K2 D2 R T, a Kalibr camchain, an ASL/EuRoC mav0 folder) is refused" in text
    assert "Default: a --gt sequence's calib.json" in text
