"""io/atomic.py: nothing partial is ever left at the target path."""

import errno
import os
import shutil

import numpy as np
import pytest

from tcstereo_cli.errors import OutputError
from tcstereo_cli.io import atomic
from tcstereo_cli.io.atomic import atomic_files, atomic_save, atomic_write


def test_atomic_write_text_and_bytes(tmp_path):
    with atomic_write(tmp_path / "sub" / "a.txt", "w") as f:
        f.write("héllo\n")
    assert (tmp_path / "sub" / "a.txt").read_bytes() == "héllo\n".encode("utf-8")
    with atomic_write(tmp_path / "b.bin") as f:
        f.write(b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.txt", "b.bin", "sub"]


def test_writer_exception_leaves_no_file_and_keeps_old_version(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_write(target, "w") as f:
            f.write("partial")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_write(target, "w") as f:
            f.write("new but broken")
            raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_atomic_save_uses_suffix_and_renames(tmp_path):
    seen = []

    def write(tmp):
        seen.append(tmp)
        assert tmp.parent == tmp_path and tmp.name.startswith(".")
        np.save(tmp, np.arange(3))  # np.save would append .npy to a name without it

    out = atomic_save(tmp_path / "x.npy", write)
    assert out == tmp_path / "x.npy" and seen[0].suffix == ".npy"
    np.testing.assert_array_equal(np.load(out), [0, 1, 2])
    assert [p.name for p in tmp_path.iterdir()] == ["x.npy"]


def test_atomic_save_failure_reported_and_cleaned(tmp_path):
    def half_then_fail(tmp):
        tmp.write_bytes(b"half")
        raise ValueError("encoder crashed")

    with pytest.raises(ValueError, match="encoder crashed"):
        atomic_save(tmp_path / "y.png", half_then_fail)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OutputError, match=r"cannot write .*z\.png: the encoder reported failure"):
        atomic_save(tmp_path / "z.png", lambda tmp: False)
    with pytest.raises(OutputError, match="produced no file"):
        atomic_save(tmp_path / "z.png", lambda tmp: None)
    assert list(tmp_path.iterdir()) == []


def test_os_errors_become_output_error(tmp_path, monkeypatch):
    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "replace", no_space)
    with pytest.raises(OutputError, match=r"cannot write .*full\.txt: No space left on device"):
        with atomic_write(tmp_path / "full.txt", "w") as f:
            f.write("data")
    assert list(tmp_path.iterdir()) == []


def test_unwritable_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutputError, match=r"cannot write .*file/x\.txt: "):
        with atomic_write(blocker / "x.txt", "w") as f:
            f.write("x")


def test_bad_mode():
    with pytest.raises(ValueError, match="mode must be"):
        with atomic_write("x", "a"):
            pass


class _FullDisk:
    """A file object that takes ``room`` bytes, then fails as a full disk does."""

    def __init__(self, f, room: int) -> None:
        self.f, self.room = f, room

    def write(self, data) -> int:
        data = bytes(data)
        if len(data) > self.room:
            self.f.write(data[: self.room])
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(data)
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.f.close()


def test_a_full_disk_leaves_no_output_and_says_so(tmp_path, monkeypatch):
    """cv2.imwrite returned True on a truncated PNG, torch.save raised a RuntimeError about
    positions and np.save said 'N requested and M written'; through atomic_dump each is one
    OutputError naming the file and the full disk, and nothing is left under any name."""
    import torch

    from tcstereo_cli.io.disparity import write_npy, write_png

    real_fdopen = os.fdopen
    monkeypatch.setattr(atomic.os, "fdopen", lambda fd, *a, **k: _FullDisk(real_fdopen(fd, *a, **k), 100))
    image = np.random.default_rng(0).integers(0, 256, (32, 48, 3), dtype=np.uint8)
    writers = {
        "a.png": lambda p: write_png(p, image),
        "a.npy": lambda p: write_npy(p, image.astype(np.float32)),
        "a.pt": lambda p: atomic.atomic_dump(p, lambda f: torch.save({"x": torch.zeros(1000)}, f)),
    }
    for name, write in writers.items():
        with pytest.raises(OutputError, match=rf"cannot write .*{name}: No space left on device$"):
            write(tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def test_is_temporary_knows_the_names_atomic_path_gives(tmp_path):
    """run --resume / --overwrite clean up by this test, so it must match what atomic_path makes."""
    for name in ("000012.png", "run.json", "disparity.mp4", "noext"):
        with atomic.atomic_path(tmp_path / name) as tmp:
            assert atomic.is_temporary(tmp.name), tmp.name
            tmp.write_bytes(b"x")
    assert not any(atomic.is_temporary(n) for n in ("000012.png", ".hidden.png", ".a.tmp-xyz.png", "a.tmp-0badc0de.png"))


def test_atomic_files_replace_all_or_none(tmp_path, monkeypatch):
    """The disk fills while the third of three files is written: the first two, already
    written to their temporaries, are not renamed either, so the set stays the old one."""
    names = [tmp_path / n for n in ("a.json", "b.md", "c.png")]
    assert atomic_files({p: b"old " + p.name.encode() for p in names}) == names
    real_fsync, calls = os.fsync, []

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    with pytest.raises(OutputError, match=r"cannot write .*c\.png: No space left on device$"):
        atomic_files({p: b"new" for p in names})
    assert [p.read_bytes() for p in names] == [b"old a.json", b"old b.md", b"old c.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.md", "c.png"]  # no temporaries
    # a folder where a file goes: found before anything is written (its rename would fail after the others')
    monkeypatch.setattr(atomic.os, "fsync", real_fsync)
    (tmp_path / "d.md").mkdir()
    with pytest.raises(OutputError, match=r"cannot write .*d\.md: Is a directory$"):
        atomic_files({names[0]: b"new", tmp_path / "d.md": b"new", names[2]: b"new"})
    assert [p.read_bytes() for p in names] == [b"old a.json", b"old b.md", b"old c.png"]


def test_a_file_in_the_way_of_the_folder_is_named(tmp_path):
    """-o v2.mp4/x.ply said "cannot write v2.mp4/x.ply: File exists"."""
    blocker = tmp_path / "v2.mp4"
    blocker.write_text("")
    for target in (blocker / "x.ply", blocker / "sub" / "x.ply"):
        with pytest.raises(OutputError) as err:
            with atomic_write(target, "w") as f:
                f.write("x")
        assert str(err.value) == f"cannot write {target}: {blocker} is a file, not a folder"
        with pytest.raises(OutputError) as err:
            atomic.check_writable(target)
        assert str(err.value) == f"cannot write {target}: {blocker} is a file, not a folder"


def test_check_writable_leaves_nothing_behind(tmp_path, monkeypatch):
    """A command finds an output it cannot write before its work, not after it; the folders the check
    made are removed again (test_check_writable_leaves_no_folder_it_made)."""
    atomic.check_writable(tmp_path / "new" / "deeper" / "x.ply")
    assert not (tmp_path / "new").exists()
    (tmp_path / "new").mkdir()

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(atomic.os, "open", read_only)
    with pytest.raises(OutputError) as err:
        atomic.check_writable(tmp_path / "x.ply")
    assert str(err.value) == f"cannot write {tmp_path / 'x.ply'}: Read-only file system"
    assert list(tmp_path.iterdir()) == [tmp_path / "new"]


def test_check_writable_leaves_no_folder_it_made(tmp_path):
    """The check creates the missing folders to try a temporary there, then removes them: a command
    that fails after it leaves no empty folder; the atomic write makes them again."""
    target = tmp_path / "new" / "deeper" / "out.ply"
    atomic.check_writable(target)
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "kept").mkdir()
    atomic.check_writable(tmp_path / "kept" / "a" / "x.mp4")
    assert [p.name for p in tmp_path.iterdir()] == ["kept"] and list((tmp_path / "kept").iterdir()) == []
    with atomic_write(target) as f:
        f.write(b"ply")
    assert target.read_bytes() == b"ply"


def test_check_writable_removes_its_folders_when_the_check_fails(tmp_path, monkeypatch):
    def refuse(tmp):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(atomic, "_create", refuse)
    with pytest.raises(OutputError, match="Permission denied"):
        atomic.check_writable(tmp_path / "a" / "b" / "c.ply")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- the mode of a file written anew


@pytest.fixture
def umask_022():
    """The umask 0o022 for the test (the mode of a new file is 0o644), the process's own after it."""
    before = os.umask(0o022)
    yield
    os.umask(before)


def _mode(path) -> int:
    return os.stat(path).st_mode & 0o7777


def _mkstemp_writer(tmp) -> None:
    """A library that writes its file as ``tempfile.mkstemp`` makes one: mode 0o600."""
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    os.write(fd, b"data")
    os.close(fd)


def _rewrite(kind: str, path) -> None:
    """``path`` written by the atomic writer ``kind``."""
    if kind == "atomic_write":
        with atomic_write(path, "w") as f:
            f.write("{}\n")
    elif kind == "atomic_save":
        atomic_save(path, _mkstemp_writer)
    elif kind == "atomic_dump":
        atomic.atomic_dump(path, lambda f: f.write(b"data"))
    else:
        atomic_files({path: b"data"})


@pytest.mark.parametrize("kind", ["atomic_write", "atomic_save", "atomic_dump", "atomic_files"])
@pytest.mark.parametrize("mode", [0o600, 0o664, 0o640, 0o444])
def test_a_rewrite_keeps_the_mode_of_the_file_it_replaces(tmp_path, umask_022, kind, mode):
    """run.json chmod'ed to 600 (or 664) came back 644 after every rewrite: the temporary's mode."""
    target = tmp_path / "run.json"
    target.write_text("old")
    target.chmod(mode)
    _rewrite(kind, target)
    assert _mode(target) == mode and target.read_bytes() != b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["run.json"]  # no temporary, no probe left


@pytest.mark.parametrize("kind", ["atomic_write", "atomic_save", "atomic_dump", "atomic_files"])
def test_a_new_file_gets_the_mode_the_umask_gives(tmp_path, kind):
    """Not the 0o600 of a writer that makes its file as mkstemp does (atomic_save gave 0o600)."""
    before = os.umask(0o027)
    try:
        _rewrite(kind, tmp_path / "new.bin")
    finally:
        os.umask(before)
    assert _mode(tmp_path / "new.bin") == 0o640
    assert [p.name for p in tmp_path.iterdir()] == ["new.bin"]


def test_a_rewrite_through_a_link_keeps_the_mode_of_the_file_it_names(tmp_path, umask_022):
    real, link = tmp_path / "real.json", tmp_path / "run.json"
    real.write_text("old")
    real.chmod(0o660)
    link.symlink_to(real)
    _rewrite("atomic_write", link)
    assert _mode(link) == 0o660 and link.read_text() == "{}\n"


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="giving a file another owner needs root")
def test_a_rewrite_by_root_keeps_the_owner_and_group(tmp_path, umask_022):
    """root rewriting a user's run.json (a --resume under sudo) left it root's, 644."""
    target = tmp_path / "run.json"
    target.write_text("old")
    os.chown(target, 4321, 4322)
    target.chmod(0o600)
    _rewrite("atomic_write", target)
    found = os.stat(target)
    assert (found.st_uid, found.st_gid, found.st_mode & 0o7777) == (4321, 4322, 0o600)


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="giving a file another owner needs root")
def test_a_rewrite_through_a_link_takes_no_owner_from_the_file_it_names(tmp_path, umask_022):
    """The link is replaced by a file of the writer's: the owner of the file it named, elsewhere, is another's."""
    real, link = tmp_path / "theirs.json", tmp_path / "run.json"
    real.write_text("old")
    os.chown(real, 4321, 4322)
    real.chmod(0o640)
    link.symlink_to(real)
    _rewrite("atomic_write", link)
    found = os.stat(link)
    assert (found.st_uid, found.st_gid, found.st_mode & 0o7777) == (os.geteuid(), os.getegid(), 0o640)


@pytest.mark.parametrize("renamed", [True, False], ids=["after-a-rename", "before-a-rename"])
def test_atomic_files_finish_their_renames_when_interrupted(tmp_path, monkeypatch, renamed):
    """Ctrl-C between two renames left the first file new and the others old: the renames now go on
    to the last, and the interruption is raised after them."""
    names = [tmp_path / n for n in ("a.json", "b.md", "c.png")]
    atomic_files({p: b"old" for p in names})
    real_replace, calls = os.replace, []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == 1 and renamed:  # the first rename done, then the signal's KeyboardInterrupt
            real_replace(src, dst)
            raise KeyboardInterrupt
        if len(calls) == 2 and not renamed:  # the second interrupted before it renamed
            raise KeyboardInterrupt
        real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        atomic_files({p: b"new" for p in names})
    assert [p.read_bytes() for p in names] == [b"new", b"new", b"new"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.md", "c.png"]  # no temporaries


def test_atomic_files_interrupted_before_the_renames_leave_every_file_old(tmp_path, monkeypatch):
    names = [tmp_path / n for n in ("a.json", "b.md")]
    atomic_files({p: b"old" for p in names})
    real_fsync, calls = os.fsync, []

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real_fsync(fd)

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    with pytest.raises(KeyboardInterrupt):
        atomic_files({p: b"new" for p in names})
    assert [p.read_bytes() for p in names] == [b"old", b"old"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.md"]


def test_a_kept_folder_removed_or_replaced_is_not_written_into(tmp_path):
    """A run's writes made its removed output folder again (and the folder above it) and went on."""
    out = tmp_path / "runs" / "out"
    out.mkdir(parents=True)
    with atomic.kept_folder(out):
        with atomic_write(out / "disp" / "000000.png") as f:  # a folder inside it is made as before
            f.write(b"0")
        shutil.rmtree(tmp_path / "runs")
        for target in (out / "run.json", out / "disp" / "000001.png"):
            with pytest.raises(OutputError) as caught:
                with atomic_write(target, "w") as f:
                    f.write("x")
            assert str(caught.value) == (f"the output folder {out} was removed while the run wrote into it; the run "
                                         "stopped, and writes nothing more there")
        assert not (tmp_path / "runs").exists()
        out.mkdir(parents=True)  # another folder at its path
        with pytest.raises(OutputError, match="was replaced by another file or folder while the run wrote into it"):
            atomic_files({out / "a.md": b"a"})
        assert list(out.iterdir()) == []
    with atomic_write(out / "disp" / "x.png") as f:  # no longer kept: written as any folder
        f.write(b"x")
