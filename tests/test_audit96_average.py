"""Audit 96: ``python -m tcstereo_cli.train.average OUT CKPT...`` replaced OUT's weights without
asking, its own input checkpoints included, and a file as OUT was a traceback. Now a folder that
holds weights files needs ``--overwrite``, an input checkpoint is never replaced, a file in the way
is one line, and the three release files are replaced as one."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from test_predictor import TINY  # a tiny network: its checkpoints are written and read in milliseconds

from tcstereo_cli.errors import OutputError
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.model.weights import export_weights, load_checkpoint, save_checkpoint
from tcstereo_cli.train.average import average_checkpoints, main


def _tiny_checkpoint(path: Path, seed: int) -> Path:
    torch.manual_seed(seed)
    save_checkpoint(path, TCStereo(TINY), "fast", {"steps": 2})
    return path


@pytest.fixture
def sources(tmp_path: Path) -> list[Path]:
    """Two tiny checkpoints, each the ``model.pt`` of its own folder, as ``tcstereo train`` leaves them."""
    return [_tiny_checkpoint(tmp_path / name / "model.pt", seed) for seed, name in enumerate(("a", "b"))]


def _contents(folder: Path) -> dict[str, bytes]:
    """Every file in ``folder`` (hidden temporaries included), by name."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def test_a_folder_holding_weights_is_refused_without_overwrite(tmp_path: Path, sources: list[Path], capsys) -> None:
    soup = tmp_path / "soup"
    assert main([str(soup), *map(str, sources)]) == 0
    before = _contents(soup)
    capsys.readouterr()
    assert main([str(soup), *map(str, sources), "--weights", "0.9,0.1"]) == 1
    err = _one_line_error(capsys)
    assert err == (f"error: {soup} holds model.pt, model_fp16.pt, model_fp16.json; "
                   "pass --overwrite to replace them, or choose another folder")
    assert _contents(soup) == before  # nothing written, no temporary left
    with pytest.raises(OutputError, match="pass --overwrite"):  # the library asks as the command does
        average_checkpoints(sources, soup)
    (soup / "model.pt").unlink()  # one weights file is enough to refuse
    with pytest.raises(OutputError, match=r"holds model_fp16.pt, model_fp16.json; pass --overwrite to replace them"):
        average_checkpoints(sources, soup)


def test_overwrite_replaces_the_weights_files(tmp_path: Path, sources: list[Path], capsys) -> None:
    soup = tmp_path / "soup"
    assert main([str(soup), *map(str, sources)]) == 0
    even = load_checkpoint(soup / "model.pt")[1]["sha256"]
    assert main([str(soup), *map(str, sources), "--weights", "0.9,0.1", "--overwrite"]) == 0
    meta = load_checkpoint(soup / "model.pt")[1]
    assert meta["sha256"] != even and [e["weight"] for e in meta["extra"]["averaged"]] == [0.9, 0.1]
    # the three release files, and no temporary left
    assert sorted(p.name for p in soup.iterdir()) == ["model.pt", "model_fp16.json", "model_fp16.pt"]


@pytest.mark.parametrize("overwrite", [False, True])
@pytest.mark.parametrize("name", ["model.pt", "model_fp16.pt"])
def test_an_input_checkpoint_is_never_replaced(tmp_path: Path, sources: list[Path], name: str, overwrite: bool,
                                               capsys) -> None:
    first = sources[0] if name == "model.pt" else _tiny_checkpoint(sources[0].parent / name, 0)
    inputs = [first, sources[1]]
    before = _contents(first.parent)
    assert main([str(first.parent), *map(str, inputs), *(["--overwrite"] if overwrite else [])]) == 1
    err = _one_line_error(capsys)
    assert err == (f"error: {first.parent / name} would replace the input checkpoint {first}; "
                   "write the average to another folder")
    assert _contents(first.parent) == before


def test_an_input_reached_through_a_link_or_dotdot_is_never_replaced(tmp_path: Path, sources: list[Path]) -> None:
    before = sources[0].read_bytes()
    (tmp_path / "link").symlink_to(tmp_path / "a", target_is_directory=True)
    for out in (tmp_path / "link", tmp_path / "b" / ".." / "a"):  # OUT names the input's folder another way
        with pytest.raises(OutputError, match=f"would replace the input checkpoint {sources[0]};"):
            average_checkpoints(sources, out, overwrite=True)
    (tmp_path / "soup").mkdir()
    named = tmp_path / "soup" / "model.pt"
    named.symlink_to(sources[0])  # the input given by a link that OUT's model.pt is
    with pytest.raises(OutputError, match=f"would replace the input checkpoint {named};"):
        average_checkpoints([named, sources[1]], tmp_path / "soup", overwrite=True)
    assert sources[0].read_bytes() == before and named.is_symlink()


def test_a_link_in_out_to_an_input_is_replaced_not_the_input(tmp_path: Path, sources: list[Path]) -> None:
    """OUT/model.pt a link to an input given by its own name: the write replaces the link, and
    the input stays as it was, so that ``--overwrite`` is all it takes."""
    before = sources[0].read_bytes()
    (tmp_path / "soup").mkdir()
    (tmp_path / "soup" / "model.pt").symlink_to(sources[0])
    with pytest.raises(OutputError, match="holds model.pt; pass --overwrite to replace it,"):
        average_checkpoints(sources, tmp_path / "soup")
    average_checkpoints(sources, tmp_path / "soup", overwrite=True)
    assert not (tmp_path / "soup" / "model.pt").is_symlink() and sources[0].read_bytes() == before


@pytest.mark.parametrize("out", ["afile", "afile/sub"])
def test_an_output_that_is_or_lies_in_a_file_is_one_line(tmp_path: Path, sources: list[Path], out: str,
                                                        capsys) -> None:
    (tmp_path / "afile").write_text("x\n")
    assert main([str(tmp_path / out), *map(str, sources)]) == 1
    err = _one_line_error(capsys)
    assert err == f"error: cannot write {tmp_path / out / 'model.pt'}: {tmp_path / 'afile'} is a file, not a folder"
    assert (tmp_path / "afile").read_text() == "x\n"


def test_export_weights_into_a_file_is_one_line(tmp_path: Path) -> None:
    """``tcstereo train`` exports into its run folder as before; a file there is said of the folder."""
    (tmp_path / "afile").write_text("x\n")
    with pytest.raises(OutputError, match=f"^cannot write {tmp_path / 'afile'}: it is a file, not a folder$"):
        export_weights(tmp_path / "afile", TCStereo(TINY), "fast", {"steps": 0})


def test_the_release_files_are_replaced_as_one(tmp_path: Path, sources: list[Path], capsys) -> None:
    """A write that fails on one of the three files (here a folder where model_fp16.json goes)
    leaves the others as they were: never the fp32 weights of one average beside the fp16 of another."""
    soup = tmp_path / "soup"
    assert main([str(soup), *map(str, sources)]) == 0
    (soup / "model_fp16.json").unlink()
    (soup / "model_fp16.json").mkdir()
    before = _contents(soup)
    capsys.readouterr()
    assert main([str(soup), *map(str, sources), "--weights", "0.9,0.1", "--overwrite"]) == 1
    err = _one_line_error(capsys)
    assert err == f"error: cannot write {soup / 'model_fp16.json'}: Is a directory"
    assert _contents(soup) == before
