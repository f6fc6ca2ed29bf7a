"""``tcstereo eval RUN`` with neither --gt nor --poses: a run given a pose file (``tcstereo run --poses
FILE``, run.json ``settings.poses``) is scored for its self-consistency with that file, while its
sha256 is the one recorded, and the run's calibration, as ``eval RUN --gt DISP`` takes them; it was
refused up front ("nothing to evaluate"). A run given none, one whose file changed since, and a
``--poses auto`` run (whose estimate, made from the predictions scored, is taken only when given)
are still refused, saying why and what to give.

Every sequence is conftest's 4 frames of 64x48, every run SGBM at ``--max-disp 16``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.evaluation import evaluate

REFUSAL = "Error: nothing to evaluate: give --gt, or --poses with a calibration, or --ref-poses"


def invoke(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture
def runs(make_sequence, tmp_path: Path) -> tuple[Path, Path, Path]:
    """``(a plain folder of predictions, a run given a copy of the sequence's poses, a run given none)``
    of conftest's 4-frame 64x48 sequence."""
    seq = make_sequence(tmp_path / "seq")
    (tmp_path / "poses").mkdir()
    shutil.copy(seq.poses_tum, tmp_path / "poses" / "traj_tum.txt")
    made = []
    for name, extra in (("posed", ("--poses", tmp_path / "poses" / "traj_tum.txt")), ("bare", ())):
        res = invoke("run", seq.left, seq.right, "--calib", seq.calib, "--method", "sgbm", "--max-disp", "16",
                     "--no-video", "-q", "--format", "npy", "-o", tmp_path / name, *extra)
        assert res.exit_code == 0, res.output
        made.append(tmp_path / name)
    plain = shutil.copytree(made[1] / "disp", tmp_path / "plain")
    return plain, made[0], made[1]


def _copy(run: Path, to: Path) -> Path:
    shutil.copytree(run, to)
    return to


def test_eval_of_a_run_given_a_pose_file_takes_it_without_gt_or_poses(runs: tuple[Path, Path, Path]) -> None:
    """The same self-consistency as ``--poses FILE`` given, with the run's calibration, and a note
    naming the file; for the run itself, its disp/ and the library alike."""
    _, run, _ = runs
    poses = Path(json.loads((run / "run.json").read_text())["settings"]["poses"]["path"])
    given = invoke("eval", run, "--poses", poses, "--json")
    assert given.exit_code == 0, given.output
    expected = json.loads(given.output)
    assert len(expected["self_consistency_pairs"]) == 3
    for pred in (run, run / "disp"):
        res = invoke("eval", pred, "--json")
        assert res.exit_code == 0, res.output
        data = json.loads(res.output)
        assert data["summary"] == expected["summary"]
        assert data["self_consistency_pairs"] == expected["self_consistency_pairs"]
        assert data["inputs"]["poses"] == str(poses) and data["inputs"]["calib"] == str(run / "run.json")
        assert (f"the poses are {poses}, the pose file the run used (run.json settings.poses, unchanged since, by "
                "the sha256 it records); pass --poses FILE for others") in data["notes"]
    res = invoke("eval", run)  # the tables, the note on stderr
    assert res.exit_code == 0, res.output
    assert "Self-consistency" in res.output and f"note: the poses are {poses}" in res.output
    r = evaluate(run)
    assert r.summary["self_consistency"] == evaluate(run, poses=poses).summary["self_consistency"]


def test_eval_of_a_run_with_no_poses_to_take_is_refused_saying_why(runs: tuple[Path, Path, Path],
                                                                    tmp_path: Path) -> None:
    """A plain folder, a run given no pose file, a run whose pose file changed since, a --poses auto
    run (with and without its poses_tum.txt): refused up front (exit 2), saying what to give."""
    plain, posed, bare = runs
    cases = [(plain, ""),
             (bare, f" (the run in {bare} was given no pose file: its run.json settings.poses records none)")]
    changed = _copy(posed, tmp_path / "changed")  # its record names the pose file it was given
    poses = Path(json.loads((changed / "run.json").read_text())["settings"]["poses"]["path"])
    moved = tmp_path / "moved_poses.txt"
    shutil.copy(poses, moved)
    record = json.loads((changed / "run.json").read_text())
    record["settings"]["poses"]["path"] = str(moved)
    (changed / "run.json").write_text(json.dumps(record))
    moved.write_text("# the same poses, another file\n" + moved.read_text())
    cases.append((changed, f" (the run used {moved}, which has changed since, its sha256 not the one run.json "
                           "settings.poses records; give it to use it as it is now)"))
    auto = _copy(bare, tmp_path / "auto")
    record = json.loads((auto / "run.json").read_text())
    record["settings"]["poses"] = {"source": "auto"}
    (auto / "run.json").write_text(json.dumps(record))
    cases.append((auto, f" (the run in {auto} estimated its poses (--poses auto) and wrote no poses_tum.txt)"))
    estimated = _copy(auto, tmp_path / "estimated")
    shutil.copy(poses, estimated / "poses_tum.txt")  # as though the run had estimated them
    cases.append((estimated, f" (the run in {estimated} estimated its poses (--poses auto) from these same "
                             "predictions, which eval does not take unasked: give --poses "
                             f"{estimated / 'poses_tum.txt'} for their self-consistency under that estimate)"))
    for pred, why in cases:
        res = invoke("eval", pred)
        assert res.exit_code == 2, res.output
        assert f"{REFUSAL}{why}" in " ".join(res.output.split()), res.output
        assert "Traceback" not in res.output
    # what the refusal names is what is taken when given
    res = invoke("eval", estimated, "--poses", estimated / "poses_tum.txt", "--json")
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.output)["self_consistency_pairs"]) == 3
    # the library says why too
    with pytest.raises(InputError) as err:
        evaluate(estimated)
    assert str(err.value).endswith(f"(the run in {estimated} estimated its poses (--poses auto) from these same "
                                   "predictions, which eval does not take unasked: give --poses "
                                   f"{estimated / 'poses_tum.txt'} for their self-consistency under that estimate)")
