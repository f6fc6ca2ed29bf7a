"""What a refused ``tcstereo run --resume`` says about the calibration, the poses and the weights: a
calibration file whose contents changed is named as a file that changed, with what differs; ``--poses``,
``--calib`` (or its flags) and a method's file given on one side only are named with both values, as the
other options are (``--poses FILE then none``); a file given by another path, or flags of the same values
as a file, is another option, never a file that changed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

import test_resume_point
from test_run_lifecycle import _config  # the run settings
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.methods.tcstereo import DEFAULT_WEIGHTS
from tcstereo_cli.pipeline import run_sequence
from tcstereo_cli.resume_settings import changed_input_message, option_differences
from tcstereo_cli.run_folder import differences

tiny_weights = test_resume_point.tiny_weights  # the fixture: a checkpoint of the tiny network

_FRESH = "use --overwrite for a fresh run, or another -o"
_OPTIONS = "give the same options, or " + _FRESH


def _run(seq, out: Path, *options: str):
    """``tcstereo run LEFT RIGHT -o OUT --method sgbm --max-disp 16 -q --no-video OPTIONS``."""
    return CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "sgbm",
                                    "--max-disp", "16", "-q", "--no-video", *options])


def _refusal(result) -> str:
    assert result.exit_code == 1, result.output
    return result.output.removeprefix("Error: ").rstrip("\n")


def _calib_copy(seq, path: Path) -> Path:
    path.write_text(seq.calib.read_text())
    return path


def _edit_calib(path: Path, **values: float) -> None:
    doc = json.loads(path.read_text())
    doc.update(values)
    path.write_text(json.dumps(doc))


def _flags(seq, baseline: float | None = None) -> list[str]:
    """The calibration flags of the sequence's calibration (``--baseline`` ``baseline`` where given)."""
    doc = json.loads(seq.calib.read_text())
    return ["--fx", repr(doc["fx"]), "--fy", repr(doc["fy"]), "--cx", repr(doc["cx"]), "--cy", repr(doc["cy"]),
            "--baseline", repr(doc["baseline"] if baseline is None else baseline)]


# ---------------------------------------------------------------- 1. a calibration file that changed


def test_a_calibration_file_that_changed_is_named_with_what_differs(stereo_sequence, tmp_path):
    """It was refused as other options: "--calib", though the same --calib was given."""
    seq, out = stereo_sequence, tmp_path / "o"
    calib = _calib_copy(seq, tmp_path / "mycal.json")
    assert _run(seq, out, "--calib", str(calib)).exit_code == 0
    (out / "disp" / "000002.png").unlink()
    _edit_calib(calib, baseline=0.5)
    expected = (f"--resume: the calibration file {calib.resolve()} changed since {out / 'run.json'} was made "
                f"(baseline 0.1 then 0.5 m); {_FRESH}")
    assert _refusal(_run(seq, out, "--calib", str(calib), "--resume")) == expected
    # wherever its difference lies among other options that differ, as a changed pose file is
    assert _refusal(_run(seq, out, "--calib", str(calib), "--resume", "--end", "2", "--depth")) == expected
    _edit_calib(calib, baseline=0.1, fx=40.0, cx=30.0)
    assert _refusal(_run(seq, out, "--calib", str(calib), "--resume")) == (
        f"--resume: the calibration file {calib.resolve()} changed since {out / 'run.json'} was made "
        f"(fx 50 then 40 px; cx 31.5 then 30 px); {_FRESH}")
    _edit_calib(calib, fx=50.0, cx=31.5)  # as it was: the run goes on
    result = _run(seq, out, "--calib", str(calib), "--resume")
    assert result.exit_code == 0, result.output
    assert (out / "disp" / "000002.png").is_file()


def test_a_calibration_file_of_the_same_values_by_another_path_is_another_option(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "o"
    first, second = _calib_copy(seq, tmp_path / "a.json"), _calib_copy(seq, tmp_path / "b.json")
    assert _run(seq, out, "--calib", str(first)).exit_code == 0
    assert _refusal(_run(seq, out, "--calib", str(second), "--resume")) == (
        f"--resume: {out / 'run.json'} was made with other options: --calib {first.resolve()} then "
        f"{second.resolve()}; {_OPTIONS}")
    _edit_calib(second, baseline=0.5)  # another file, other values: still another option, not a change
    assert _refusal(_run(seq, out, "--calib", str(second), "--resume")) == (
        f"--resume: {out / 'run.json'} was made with other options: --calib {first.resolve()} then "
        f"{second.resolve()}; {_OPTIONS}")


def _settings_of(calibration_input: dict[str, Any], source: str = "/data/calib.json",
                 left: str = "/data/image_2") -> dict[str, Any]:
    return {"inputs": {"left": {"path": left}}, "calibration_input": calibration_input,
            "calibration_source": source}


def test_a_calibration_that_differs_with_left_s_folder_is_not_named_as_a_changed_file():
    """LEFT's folder picks a KITTI file's camera pair: with LEFT given otherwise, the values of the same
    file may differ without the file changing; LEFT is the option named (not ``--calib``, given alike)."""
    old = _settings_of({"fx": 50.0, "baseline_m": 0.1})
    new = _settings_of({"fx": 50.0, "baseline_m": 0.5}, left="/data/image_0")
    diffs = differences(old, new)
    assert diffs == ["inputs.left.path", "calibration_input.baseline_m"]
    assert changed_input_message(diffs, new, old, (), Path("o/run.json")) is None
    assert option_differences(old, new, diffs) == ["LEFT /data/image_2 then /data/image_0"]


def test_a_changed_rig_file_names_its_entries_that_differ():
    rig = {"K1": [[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]], "T": [-0.1, 0, 0], "lens_model": "pinhole"}
    old = _settings_of(rig)
    new = _settings_of({**rig, "K1": [[40.0, 0, 31.5], [0, 40.0, 23.5], [0, 0, 1]], "T": [-0.2, 0, 0],
                        "lens_model": "fisheye"})
    diffs = differences(old, new)
    assert changed_input_message(diffs, new, old, (), Path("o/run.json")) == (
        f"--resume: the calibration file /data/calib.json changed since o/run.json was made (T -0.1,0,0 then "
        f"-0.2,0,0; lens_model pinhole then fisheye; K1 differs); {_FRESH}")


# ---------------------------------------------------------------- 2. the calibration given on one side only


def test_a_calibration_given_on_one_side_only_is_named_with_both_values(stereo_sequence, tmp_path):
    """``--calib`` was named alone, without the file, the flags or ``none``."""
    seq, out = stereo_sequence, tmp_path / "o"
    calib = seq.calib.resolve()
    assert _run(seq, out, "--calib", str(seq.calib)).exit_code == 0
    assert _refusal(_run(seq, out, "--resume")) == (
        f"--resume: {out / 'run.json'} was made with other options: --calib {calib} then no calibration; {_OPTIONS}")
    assert _refusal(_run(seq, out, "--resume", *_flags(seq))) == (
        f"--resume: {out / 'run.json'} was made with other options: --calib {calib} then --fx 50 --fy 50 --cx 31.5 "
        f"--cy 23.5 --baseline 0.1; {_OPTIONS}")
    assert _run(seq, out, "--overwrite").exit_code == 0  # no calibration
    assert _refusal(_run(seq, out, "--resume", "--calib", str(seq.calib))) == (
        f"--resume: {out / 'run.json'} was made with other options: no calibration then --calib {calib}; {_OPTIONS}")
    assert _refusal(_run(seq, out, "--resume", *_flags(seq))) == (
        f"--resume: {out / 'run.json'} was made with other options: no calibration then --fx 50 --fy 50 --cx 31.5 "
        f"--cy 23.5 --baseline 0.1; {_OPTIONS}")


def test_calibration_flags_are_named_as_flags(stereo_sequence, tmp_path):
    """Flags resumed with a file of the same values were "--calib flags then FILE"; other flags "--calib"."""
    seq, out = stereo_sequence, tmp_path / "o"
    assert _run(seq, out, *_flags(seq)).exit_code == 0
    assert _refusal(_run(seq, out, "--resume", "--calib", str(seq.calib))) == (
        f"--resume: {out / 'run.json'} was made with other options: --fx 50 --fy 50 --cx 31.5 --cy 23.5 "
        f"--baseline 0.1 then --calib {seq.calib.resolve()}; {_OPTIONS}")
    assert _refusal(_run(seq, out, "--resume", *_flags(seq, baseline=0.25))) == (
        f"--resume: {out / 'run.json'} was made with other options: --baseline 0.1 then 0.25; {_OPTIONS}")
    assert _refusal(_run(seq, out, "--resume")) == (
        f"--resume: {out / 'run.json'} was made with other options: --fx 50 --fy 50 --cx 31.5 --cy 23.5 "
        f"--baseline 0.1 then no calibration; {_OPTIONS}")
    assert _run(seq, out, "--resume", *_flags(seq)).exit_code == 0


def test_a_value_is_given_in_full_where_six_digits_would_show_two_alike():
    """``--fx 45.70073621574767`` resumed with ``--fx 45.7007`` read "--fx 45.7007 then 45.7007"."""
    values = {"fx": 45.70073621574767, "fy": 45.7, "cx": 31.5, "cy": 23.5, "baseline_m": 0.2}
    old = {"calibration_input": values, "calibration_source": "flags"}
    new = {"calibration_input": {**values, "fx": 45.7007}, "calibration_source": "flags"}
    assert option_differences(old, new, differences(old, new)) == ["--fx 45.70073621574767 then 45.7007"]


# ---------------------------------------------------------------- 3. --poses given on one side only


def test_poses_given_on_one_side_only_are_named_with_both_values(stereo_sequence, tmp_path):
    """``--poses`` was named alone; from ``auto`` to a file, ``--pose-format`` too, which neither gave."""
    seq, out = stereo_sequence, tmp_path / "o"
    calib, poses = ["--calib", str(seq.calib)], seq.poses_tum.resolve()
    assert _run(seq, out, *calib, "--poses", str(seq.poses_tum)).exit_code == 0
    assert _refusal(_run(seq, out, *calib, "--resume", "--end", "2")) == (
        f"--resume: {out / 'run.json'} was made with other options: --end 4 then 2, --poses {poses} then none; "
        f"{_OPTIONS}")
    assert _refusal(_run(seq, out, *calib, "--resume", "--poses", "auto")) == (
        f"--resume: {out / 'run.json'} was made with other options: --poses {poses} then auto; {_OPTIONS}")
    assert _run(seq, out, *calib, "--overwrite").exit_code == 0  # no poses
    assert _refusal(_run(seq, out, *calib, "--resume", "--poses", str(seq.poses_tum))) == (
        f"--resume: {out / 'run.json'} was made with other options: --poses none then {poses}; {_OPTIONS}")
    assert _run(seq, out, *calib, "--overwrite", "--poses", "auto").exit_code == 0
    assert _refusal(_run(seq, out, *calib, "--resume", "--poses", str(seq.poses_kitti))) == (
        f"--resume: {out / 'run.json'} was made with other options: --poses auto then {seq.poses_kitti.resolve()}; "
        f"{_OPTIONS}")
    assert _refusal(_run(seq, out, *calib, "--resume")) == (
        f"--resume: {out / 'run.json'} was made with other options: --poses auto then none; {_OPTIONS}")


def test_a_pose_file_s_format_is_named_beside_a_pose_file_only():
    old = {"poses": {"path": "/data/a.txt", "format": "tum", "count": 4, "sha256": "1"}}
    same = {"poses": {**old["poses"], "format": "kitti"}}
    other = {"poses": {"path": "/data/b.txt", "format": "kitti", "count": 4, "sha256": "1"}}
    assert option_differences(old, same, differences(old, same)) == ["--pose-format tum then kitti"]
    assert option_differences(old, other, differences(old, other)) == [
        "--poses /data/a.txt then /data/b.txt", "--pose-format tum then kitti"]


# ---------------------------------------------------------------- 4. a method's file given on one side only


def test_weights_given_on_one_side_only_are_named_with_both_files(stereo_sequence, tmp_path, tiny_weights):
    """``--weights FILE`` then the shipped weights (or the other way) was named "--weights" alone."""
    seq, out = stereo_sequence, tmp_path / "o"
    net = dict(method="tcstereo", max_disp=None, end=1)
    given, shipped = {"weights": tiny_weights, "precision": "fp32"}, {"precision": "fp32"}
    run_sequence(_config(seq, out, method_options=given, **net))
    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, method_options=shipped, resume=True, **net))
    assert str(caught.value) == (f"--resume: {out / 'run.json'} was made with other options: --weights "
                                 f"{Path(tiny_weights).resolve()} then {DEFAULT_WEIGHTS}; {_OPTIONS}")
