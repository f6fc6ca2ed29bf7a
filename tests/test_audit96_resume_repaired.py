"""A run that stops on a frame file it cannot decode, and the user repairs that file: ``--resume`` refused
it ("the input changed since run.json was made (000003.png was modified since)"), so every finished frame
of a long video had to be run again. The frame was never read, so no finished frame used it: the resume
now takes it, and any other change is still refused."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.pipeline import run_sequence
from test_resume_refusals import _FRESH, _refusal, _run  # the CLI run of sgbm, and its one-line refusal
from test_run_lifecycle import _config, _tree  # the run settings, and the files a run wrote

_HINT = "; repair or replace the file, then the same command with --resume goes on from frame 3"


def _sequence(make_sequence, tmp_path: Path):
    """A 6-frame 64x48 sequence whose left frame 3 is cut short (it does not decode), and that file's
    whole bytes."""
    seq = make_sequence(tmp_path / "seq", n_frames=6)
    frame = seq.left / "000003.png"
    whole = frame.read_bytes()
    frame.write_bytes(whole[:len(whole) // 2])
    return seq, whole


def _stopped_at_frame_3(seq, out: Path) -> None:
    """Run until the cut frame stops the run: frames 0-2 are done, and the error says how to go on."""
    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, formats=("npy",)))
    assert str(caught.value).startswith(f"{seq.left / '000003.png'}: cannot decode image (frame 3): the file is cut "
                                        "off inside its 'IDAT' chunk"), str(caught.value)
    assert str(caught.value).endswith(_HINT), str(caught.value)
    doc = json.loads((out / "run.json").read_text())
    assert doc["frames_done"] == [0, 1, 2] and doc["complete"] is False and doc["error"].endswith(_HINT)
    cut = (seq.left / "000003.png").stat()
    assert doc["unread_frame"]["frame"] == 3
    assert doc["unread_frame"]["left"] == {"file": "000003.png", "size": cut.st_size, "mtime_ns": cut.st_mtime_ns}
    assert doc["unread_frame"]["right"]["file"] == "000003.png"


def _copied_again(path: Path) -> None:
    """``path`` written again with its bytes, a second later: as a copy of it made again."""
    later = path.stat().st_mtime_ns + 10**9
    path.write_bytes(path.read_bytes())
    os.utime(path, ns=(later, later))


@pytest.mark.parametrize("also_right", [False, True], ids=["left-repaired", "both-views-replaced"])
def test_the_frame_that_stopped_the_run_unread_is_taken_repaired_and_the_files_are_an_uninterrupted_run_s(
        make_sequence, tmp_path, also_right):
    seq, whole = _sequence(make_sequence, tmp_path)
    out, fresh = tmp_path / "out", tmp_path / "fresh"
    _stopped_at_frame_3(seq, out)
    (seq.left / "000003.png").write_bytes(whole)  # the user repairs the frame
    if also_right:  # and copies the other view's frame 3 again too: the method saw neither view of it
        _copied_again(seq.right / "000003.png")
    notes: list[str] = []
    result = run_sequence(_config(seq, out, formats=("npy",), resume=True), warn=notes.append)
    assert result.written == [3, 4, 5]
    files = [seq.left / "000003.png", *([seq.right / "000003.png"] if also_right else [])]
    them, are = ("them", "they are") if also_right else ("it", "it is")
    assert notes == [f"--resume: {' and '.join(map(str, files))} changed since {out / 'run.json'} was made; the run "
                     f"stopped on frame 3, which it could not read, so no finished frame used {them}: frame 3 is read "
                     f"from {them} as {are} now"]
    run_sequence(_config(seq, fresh, formats=("npy",)))  # uninterrupted, on the repaired folders
    assert _tree(out) == _tree(fresh) and len(list((out / "disp").iterdir())) == 6
    doc, ref = (json.loads((folder / "run.json").read_text()) for folder in (out, fresh))
    assert doc["complete"] is True and doc["frames_done"] == [0, 1, 2, 3, 4, 5] and "unread_frame" not in doc
    assert doc["settings"]["inputs"] == ref["settings"]["inputs"]  # the inputs' fingerprints now are recorded


def test_the_command_line_says_how_to_go_on_and_the_same_command_with_resume_does(make_sequence, tmp_path):
    """The finding's steps: the run stops on the cut frame, the user copies it again, and --resume
    goes on from frame 3."""
    seq, whole = _sequence(make_sequence, tmp_path)
    out, fresh = tmp_path / "out", tmp_path / "fresh"
    stopped = _refusal(_run(seq, out))
    assert stopped.startswith(f"{seq.left / '000003.png'}: cannot decode image (frame 3): ") and \
        stopped.endswith(_HINT), stopped
    (seq.left / "000003.png").write_bytes(whole)
    resumed = _run(seq, out, "--resume")
    assert resumed.exit_code == 0, resumed.output
    assert "6 frames, 3 written now with sgbm" in resumed.output
    assert f"--resume: {seq.left / '000003.png'} changed since {out / 'run.json'} was made" in resumed.output
    assert _run(seq, fresh).exit_code == 0
    assert _tree(out) == _tree(fresh)


@pytest.mark.parametrize("view, name", [("left", "000001.png"), ("right", "000001.png"), ("left", "000005.png")],
                         ids=["a-finished-frame", "a-finished-frame-of-the-other-view", "a-later-frame"])
def test_another_file_changed_beside_the_repaired_one_is_still_refused_and_named(make_sequence, tmp_path, view,
                                                                               name):
    """Only the file of the frame that stopped the run may change: a finished frame's (its outputs were made
    from the file before) or a later one's is the input changed, named as such, not the repaired frame
    that was modified since too; nothing is written."""
    seq, whole = _sequence(make_sequence, tmp_path)
    out = tmp_path / "out"
    _stopped_at_frame_3(seq, out)
    (seq.left / "000003.png").write_bytes(whole)
    before = (_tree(out), (out / "run.json").read_bytes())
    folder = seq.left if view == "left" else seq.right
    newest = json.loads((out / "run.json").read_text())["settings"]["inputs"][view]["fingerprint"]["newest_ns"]
    os.utime(folder / name, ns=(newest + 10**9,) * 2)  # touched: the same bytes, a later time
    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, formats=("npy",), resume=True))
    assert str(caught.value) == (f"--resume: the input {folder.resolve()} changed since {out / 'run.json'} was made "
                                 f"({name} was modified since); {_FRESH}")
    assert (_tree(out), (out / "run.json").read_bytes()) == before


def test_a_finished_frame_that_no_longer_decodes_is_no_frame_to_repair(make_sequence, tmp_path):
    """A resume that redoes frame 1 reads the finished frame 2 after it, whose file was damaged keeping
    its size and time (so its fingerprint is the same): the run stops there, but frame 2 is done, its
    outputs made from the file before, so the record names no unread frame and the error offers no
    --resume."""
    seq = make_sequence(tmp_path / "seq", n_frames=4)
    out = tmp_path / "out"
    run_sequence(_config(seq, out, formats=("npy",)))
    (out / "disp" / "000001.npy").unlink()
    frame = seq.left / "000002.png"
    stat = frame.stat()
    frame.write_bytes(bytes(stat.st_size))
    os.utime(frame, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, formats=("npy",), resume=True))
    assert str(caught.value).startswith(f"{frame}: cannot decode image (frame 2)"), str(caught.value)
    assert "--resume" not in str(caught.value)
    doc = json.loads((out / "run.json").read_text())
    assert doc["frames_done"] == [0, 1, 2, 3] and "unread_frame" not in doc


def test_a_run_made_with_overwrite_is_told_to_resume_in_its_place(make_sequence, tmp_path):
    """'the same command with --resume' was a dead end for a command with --overwrite: the two are
    refused together; the hint says to give --resume in place of --overwrite, and that command goes on."""
    seq, whole = _sequence(make_sequence, tmp_path)
    out = tmp_path / "out"
    stopped = _refusal(_run(seq, out, "--overwrite"))
    assert stopped.endswith("; repair or replace the file, then the same command with --resume in place of "
                            "--overwrite goes on from frame 3"), stopped
    (seq.left / "000003.png").write_bytes(whole)
    resumed = _run(seq, out, "--resume")
    assert resumed.exit_code == 0 and "6 frames, 3 written now with sgbm" in resumed.output, resumed.output


def test_a_frame_removed_while_the_run_went_gets_no_repair_hint(make_sequence, tmp_path):
    """A frame file deleted during the run is 'not found'; its stat when the run started, which the
    fingerprint on record holds, is not known, so no stand-in could explain it: the hint to repair and
    resume was a dead end (the resume was refused). Such a stop says only what happened."""
    seq, whole = _sequence(make_sequence, tmp_path)
    (seq.left / "000003.png").write_bytes(whole)  # whole at the start
    out = tmp_path / "out"

    def remove_frame_3(stage: str, done: int, total: int) -> None:
        if stage == "frames" and done == 2:
            (seq.left / "000003.png").unlink()

    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, formats=("npy",)), progress=remove_frame_3)
    assert "000003.png" in str(caught.value) and "repair or replace" not in str(caught.value), str(caught.value)
    assert "unread_frame" not in json.loads((out / "run.json").read_text())
