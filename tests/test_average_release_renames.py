"""The release files (:data:`~tcstereo_cli.model.weights.RELEASE_FILES`: ``model.pt``,
``model_fp16.pt``, ``model_fp16.json``) that ``python -m tcstereo_cli.train.average --overwrite``
(and ``tcstereo train``, through :func:`~tcstereo_cli.model.weights.export_weights`) writes replace
the earlier ones as one set whatever rename a fault strikes: a rename that fails (an ``OSError``)
leaves the three old, a Ctrl-C before or after any rename leaves the three new; never the fp32
weights of one average beside the fp16 of another. (``test_audit96_average`` checks a fault found
before anything is renamed.)"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

import pytest
from test_audit96_average import _contents, _one_line_error, _tiny_checkpoint

from tcstereo_cli.io import atomic
from tcstereo_cli.model.weights import RELEASE_FILES
from tcstereo_cli.train.average import main

FAULTS = [pytest.param(rename, kind, id=f"{kind}-{rename}")
          for rename in range(1, len(RELEASE_FILES) + 1)
          for kind in ("rename fails", "Ctrl-C before it", "Ctrl-C after it")]


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], Path]:
    """``(two tiny checkpoints, a folder of their average's release files)``, made once."""
    root = tmp_path_factory.mktemp("average")
    sources = [_tiny_checkpoint(root / name / "model.pt", seed) for seed, name in enumerate(("a", "b"))]
    assert main([str(root / "soup"), *map(str, sources)]) == 0
    return sources, root / "soup"


@pytest.mark.parametrize(("rename", "kind"), FAULTS)
def test_the_release_files_are_replaced_as_one_at_every_rename(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str],
                                                               made: tuple[list[Path], Path], rename: int,
                                                               kind: str) -> None:
    sources, first = made
    soup = shutil.copytree(first, tmp_path / "soup")
    before = _contents(soup)
    assert sorted(before) == sorted(RELEASE_FILES)
    capsys.readouterr()
    real_replace, calls = os.replace, []

    def replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        calls.append(Path(dst))
        if len(calls) == rename and kind == "rename fails":
            raise OSError(errno.EIO, "Input/output error")
        if len(calls) == rename and kind == "Ctrl-C before it":
            raise KeyboardInterrupt
        real_replace(src, dst)
        if len(calls) == rename and kind == "Ctrl-C after it":
            raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "replace", replace)
    argv = [str(soup), *map(str, sources), "--weights", "0.9,0.1", "--overwrite"]
    if kind == "rename fails":
        assert main(argv) == 1
        err = _one_line_error(capsys)
        assert err.startswith("error: cannot write ") and err.endswith(": Input/output error"), err
    else:
        with pytest.raises(KeyboardInterrupt):
            main(argv)
    monkeypatch.setattr(atomic.os, "replace", real_replace)
    after = _contents(soup)
    assert sorted(after) == sorted(RELEASE_FILES)  # no temporary left, none missing
    replaced = {name for name in RELEASE_FILES if after[name] != before[name]}
    # a failed rename: every file old; a Ctrl-C: the renames are finished, every file new
    assert replaced == (set() if kind == "rename fails" else set(RELEASE_FILES)), replaced
