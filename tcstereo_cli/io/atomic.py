"""Atomic file writes: a reader never sees a half-written output.

Every output of the project goes through this module. The data is written to a
hidden temporary file in the *same directory* as the target (so the final
``os.replace`` is a rename within one file system, hence atomic), flushed and
``fsync``-ed, then renamed onto the target. If anything fails, the temporary
file is removed and the target is left as it was (absent, or the old version).

Temporary names start with ``.`` (``.<stem>.tmp-<random><suffix>``) so folder
listings that skip hidden files never pick them up.

A rewrite keeps the file's permissions: the file it replaces (through a symbolic link, the
file the link names) gives the new one its permission bits (``chmod 600 run.json`` stays 600),
and a file that is no link its owner and group where this process may give them (root may; a
member of the group may give the group); a new file gets the mode a file created in its folder gets, ``0o666`` less
the umask (not the ``0o600`` of a library's ``mkstemp``). :func:`atomic_path` sets them just
before the rename, best effort: a file system without permissions (FAT) keeps the write.

Operating-system faults (full disk, no permission, read-only file system, ...)
surface as :class:`tcstereo_cli.errors.OutputError` with the message
``cannot write <path>: <reason>`` (``cannot write v.mp4/x.ply: v.mp4 is a file, not a
folder`` for a file in the way of the folder). :func:`check_writable` finds such a fault
before a command does the work whose result it is to write.

A write creates the missing folders of its path, except a folder kept with :func:`kept_folder`
(a run's output folder) and those above it: while one is kept, a write into it or below it first
checks that the folder is still the one it was when kept (its device and inode, one ``stat``), and
raises :class:`OutputError` when it was removed or replaced meanwhile, rather than create it anew.
"""

from __future__ import annotations

import io
import itertools
import os
import re
import secrets
import stat
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from tcstereo_cli.errors import OutputError

__all__ = ["atomic_dump", "atomic_files", "atomic_path", "atomic_save", "atomic_write", "cannot_write", "check_writable",
           "check_kept_folders", "is_temporary", "kept_folder"]


#: the names :func:`atomic_path` gives its temporaries: ``.<stem>.tmp-<8 hex digits><suffix>``
_TEMPORARY = re.compile(r"^\..+\.tmp-[0-9a-f]{8}(\.[A-Za-z0-9]+)?$")


def is_temporary(name: str) -> bool:
    """Whether a file name is that of an atomic write's temporary (one a killed process left)."""
    return _TEMPORARY.match(name) is not None


def cannot_write(target: str | Path, err: OSError) -> OutputError:
    """The one-line :class:`OutputError` for ``target`` that ``err`` stopped: ``"cannot write
    OUT/disp/000012.png: No space left on device"``."""
    return OutputError(f"cannot write {target}: {err.strerror or err}")


class _Kept:
    """A folder kept by :func:`kept_folder`: its absolute path, as given (not resolved), its
    ``(st_dev, st_ino)`` when kept (or ``identity``), and who writes into it, for the message.

    The folder is held open meanwhile: a folder removed keeps its inode while a descriptor holds
    it, so that a new folder made at its path cannot get the same inode number and pass for it
    (ext4 and tmpfs give a freed inode's number to the next file made)."""

    def __init__(self, folder: Path, writer: str, identity: tuple[int, int] | None = None) -> None:
        self.root = os.path.abspath(folder)  # for holds(): targets' paths are normalised alike
        # what check() looks at: the path as given, made absolute but not normalised, as the kernel
        # follows it (``lnk/../out`` is the ``out`` beside the folder the link names, not ``./out``)
        self.path = os.path.join(os.getcwd(), os.fspath(folder))
        self.shown = str(folder)  # as the caller named it, for the message
        self.fd: int | None = None
        try:
            self.fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
            found = os.fstat(self.fd)
        except OSError:  # a platform that opens no folder (Windows): its status alone
            found = os.stat(folder)
        self.identity = (found.st_dev, found.st_ino) if identity is None else identity
        self.writer = writer
        #: why the folder is no longer the writer's though it still stands (:func:`folder_emptied`)
        self.lost: str | None = None

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def holds(self, target: Path) -> bool:
        """Whether ``target`` lies in this folder or below it."""
        return os.path.abspath(target).startswith(self.root.rstrip(os.sep) + os.sep)

    def check(self) -> None:
        """Raise :class:`OutputError` when the folder is no longer the one kept."""
        if self.lost is not None:
            raise OutputError(self.lost)
        try:
            found = os.stat(self.path)
        except OSError:
            found = None
        if found is not None and stat.S_ISDIR(found.st_mode) and (found.st_dev, found.st_ino) == self.identity:
            return
        what = "removed" if found is None else "replaced by another file or folder"
        raise OutputError(f"the output folder {self.shown} was {what} while {self.writer} wrote into it; "
                          f"{self.writer} stopped, and writes nothing more there")


_KEPT: dict[int, _Kept] = {}
_KEPT_LOCK = threading.Lock()
_KEPT_KEYS = itertools.count()


@contextmanager
def kept_folder(folder: str | os.PathLike[str], writer: str = "the run",
                identity: tuple[int, int] | None = None) -> Iterator[None]:
    """While active, the atomic writes of this module into ``folder`` (an existing folder) or
    below it first check that it is still the folder it was on entry (device and inode: one
    ``stat`` a write) and never create it or a folder above it (the folders below it are created
    as before). One that was removed or replaced meanwhile (``rm -rf OUT`` while a run writes into
    it, a new ``OUT`` made by another run) makes the write raise :class:`OutputError`: ``the output
    folder OUT was removed while the run wrote into it; the run stopped, and writes nothing more
    there`` (``writer`` names who writes), rather than rebuild ``folder`` and go on writing files
    that are not where the rest of them were. Thread-safe; kept folders may nest.

    Args:
        folder: the folder kept.
        writer: who writes into it, for the message.
        identity: ``(st_dev, st_ino)`` the folder must have (that of the folder a lock was taken
            on, read from its descriptor); None: the folder's now.
    Raises:
        OSError: ``folder`` cannot be read (``stat``) on entry, without ``identity``.
    """
    kept = _Kept(Path(folder), writer, identity)
    with _KEPT_LOCK:
        key = next(_KEPT_KEYS)
        _KEPT[key] = kept
    try:
        yield
    finally:
        with _KEPT_LOCK:
            del _KEPT[key]
        kept.close()


def _kept_holding(target: Path) -> list[_Kept]:
    """The kept folders (:func:`kept_folder`) that ``target`` lies in, outermost first."""
    with _KEPT_LOCK:
        kept = [k for k in _KEPT.values() if k.holds(target)]
    return sorted(kept, key=lambda k: len(k.root))


def check_kept_folders(target: str | os.PathLike[str]) -> None:
    """Raise :class:`OutputError` when a kept folder (:func:`kept_folder`) that ``target`` lies in
    was removed or replaced; nothing else is done. For a caller that is about to write, or to
    remove files, under it."""
    for kept in _kept_holding(Path(target)):
        kept.check()


def folder_emptied(target: str | os.PathLike[str], gone: str) -> None:
    """Say that the kept folders (:func:`kept_folder`) that ``target`` lies in were emptied: ``gone``
    (``"its run.json is gone"``), a file their writer wrote there, was removed or replaced by another
    process. ``rm -rf OUT`` while a run writes into it removes the files first and can fail to remove
    the folders, which the run keeps filling, so that the folder stays the one kept. From now on every
    write of this module into them raises, as for a folder removed.

    Raises:
        OutputError: ``the output folder OUT was emptied while the run wrote into it (its run.json is
            gone); the run stopped, and writes nothing more there``.
    """
    for kept in _kept_holding(Path(target)):
        kept.lost = (f"the output folder {kept.shown} was emptied while {kept.writer} wrote into it ({gone}); "
                     f"{kept.writer} stopped, and writes nothing more there")
    check_kept_folders(target)
    raise OutputError(f"{target}: {gone}")  # in no kept folder: said as it is


def _make_folder(target: Path) -> None:
    """Create the folder of ``target`` and those missing above it, but for a kept folder
    (:func:`kept_folder`) that ``target`` lies in, which is checked instead and not created, nor a
    folder above it.

    Raises:
        OutputError: ``cannot write v.mp4/x.ply: v.mp4 is a file, not a folder`` when a file
            stands where a folder of the path should be; the kept folder was removed or replaced
            (:meth:`_Kept.check`); ``cannot write ...: <reason>`` for other faults.
    """
    kept = _kept_holding(target)
    for folder in kept:
        folder.check()
    try:
        if not kept:
            target.parent.mkdir(parents=True, exist_ok=True)
        else:  # below the innermost kept folder, one level at a time: a kept folder gone is never made
            inner = kept[-1].root
            below = Path(os.path.abspath(target.parent)).relative_to(inner).parts
            folder = Path(kept[-1].path)  # as the kernel follows it (:attr:`_Kept.path`)
            for part in below:
                folder = folder / part
                folder.mkdir(exist_ok=True)
    except OSError as err:
        for folder_kept in kept:  # removed in the meantime: say so, not "No such file or directory"
            folder_kept.check()
        refuse_a_file_in_the_way(target)
        raise cannot_write(target, err) from err


def make_output_folder(out: Path) -> None:
    """Create the output folder ``out`` and the folders missing above it, before anything is
    written there, so that a fault of the folder is said of the folder, not of the first file
    (``tcstereo train --out``, the pool renderer's folder).

    Raises:
        OutputError: ``cannot write afile/run: afile is a file, not a folder`` for a file where a
            folder of the path should be (as every atomic write says it:
            :func:`refuse_a_file_in_the_way`), ``cannot write OUT: it is a file, not a folder`` for
            ``out`` itself, ``cannot create output folder roi/sub: Permission denied`` (as
            ``tcstereo run`` says it of its ``-o``) for any other fault.
    """
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        if out.exists() and not out.is_dir():
            raise OutputError(f"cannot write {out}: it is a file, not a folder") from None
        refuse_a_file_in_the_way(out)
        raise OutputError(f"cannot create output folder {out}: {err.strerror or err}") from None


def refuse_a_file_in_the_way(target: Path) -> None:
    """Say a file that stands where a folder of ``target``'s path should be as every write says
    it, before the work whose output would need the folder.

    Raises:
        OutputError: ``cannot write afile/seq/x.png: afile is a file, not a folder`` (the outermost
            such file); nothing when every existing folder of the path is one.
    """
    blocker = next((p for p in reversed(target.parents) if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise OutputError(f"cannot write {target}: {blocker} is a file, not a folder")


def _temporary(target: Path, suffix: str | None) -> Path:
    """The hidden temporary beside ``target`` (``.<stem>.tmp-<8 hex digits><suffix>``, see
    :func:`is_temporary`); ``suffix`` defaults to that of ``target``."""
    suffix = target.suffix if suffix is None else suffix
    stem = target.name[: len(target.name) - len(suffix)] if suffix and target.name.endswith(suffix) else target.name
    return target.parent / f".{stem}.tmp-{secrets.token_hex(4)}{suffix}"


def _create(tmp: Path) -> int:
    """Open a new file at ``tmp`` for writing; its descriptor. ``O_EXCL``: never clobber a
    stranger's file; ``0o666`` lets the umask decide the permissions."""
    return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)


def _new_file_mode(target: Path) -> int | None:
    """The permission bits a new file ``target`` gets: ``0o666`` less the umask (or what its folder's
    default ACL gives), read as the kernel applies it, by creating and removing a hidden probe
    beside it (named as :func:`_temporary` names it, so that one a killed process left is taken for
    a temporary): ``os.umask`` reads the mask only by setting it, which another thread creating a
    file meanwhile would see. None when no probe can be made."""
    probe = _temporary(target, None)
    try:
        fd = _create(probe)
    except OSError:
        return None
    try:
        return stat.S_IMODE(os.fstat(fd).st_mode)
    finally:
        os.close(fd)
        _remove_quietly(probe)


def _replaced_file(target: Path) -> os.stat_result | None:
    """The status of the regular file ``target`` names (through a link, the file it names), which
    a rewrite replaces; None when there is none (a new file, a broken link, not a regular file)."""
    try:
        found = os.stat(target)
    except OSError:
        return None
    return found if stat.S_ISREG(found.st_mode) else None


def _set_permissions(tmp: Path, target: Path, own: bool) -> None:
    """Give the temporary ``tmp`` the permissions of ``target`` (see the module docstring): those of
    the file it replaces (the owner only of a file that is no link: a link names another file,
    whose owner is not this one's), else, unless :func:`_create` made it (``own``: it has them
    already), those of a new file. Best effort: a file system that keeps no permissions, or a change
    this process may not make (another user's file), leaves what it can."""
    old = _replaced_file(target)
    try:
        now = os.stat(tmp)
        mine = (now.st_uid, now.st_gid)
        if old is not None and hasattr(os, "chown") and (old.st_uid, old.st_gid) != mine and not target.is_symlink():
            try:
                os.chown(tmp, old.st_uid, old.st_gid)  # root keeps the owner too
            except OSError:
                if old.st_gid != now.st_gid:
                    try:
                        os.chown(tmp, -1, old.st_gid)  # a member of the file's group keeps the group
                    except OSError:
                        pass
        if old is not None:
            mode: int | None = stat.S_IMODE(old.st_mode) & 0o777
        else:
            mode = None if own else _new_file_mode(target)
        if mode is not None and stat.S_IMODE(now.st_mode) != mode:
            os.chmod(tmp, mode)
    except OSError:
        pass


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(directory: Path) -> None:
    """Persist the rename itself; best effort (not every platform allows opening a directory)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove_quietly(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass
    except OSError:
        pass


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it onto ``path``.

    The caller (or a library it calls) creates the file at the yielded path.
    On a normal exit the file is ``fsync``-ed, given the permissions of the file
    it replaces (or of a new file: ``0o666`` less the umask; see the module
    docstring) and renamed onto ``path``; on an exception it is deleted and the
    exception propagates (``OSError`` turned into :class:`OutputError`). Missing
    parent directories are created.

    Args:
        path: the final file path.
        suffix: suffix of the temporary file (default: the suffix of ``path``),
            for libraries that choose the format from the file name.

    Raises:
        OutputError: the directory cannot be created, the writer did not create
            the file, or the rename/fsync failed.
    """
    with _replacing(Path(path), suffix, own=False) as tmp:
        yield tmp


@contextmanager
def _replacing(target: Path, suffix: str | None, own: bool) -> Iterator[Path]:
    """:func:`atomic_path`'s work; ``own``: the caller creates the temporary with :func:`_create`
    (:func:`atomic_write`), so that a new file has its mode already."""
    tmp = _temporary(target, suffix)
    _make_folder(target)
    try:
        yield tmp
        if not tmp.exists():
            raise OutputError(f"cannot write {target}: the writer produced no file")
        _fsync_file(tmp)
        _set_permissions(tmp, target, own)  # after the fsync, which opens it to read: a 0o200 file keeps its mode
        os.replace(tmp, target)
    except OSError as err:
        _remove_quietly(tmp)
        check_kept_folders(target)  # a kept folder removed meanwhile is the fault to name
        raise cannot_write(target, err) from err
    except BaseException:
        _remove_quietly(tmp)
        raise
    _fsync_dir(target.parent)


def check_writable(path: str | os.PathLike[str]) -> None:
    """Make sure :func:`atomic_path` can write ``path``, before the work that makes its content:
    its folder is created when missing, a temporary is created there and removed, and the folders
    it created are removed again, so that a command that fails after the check (``fuse``,
    ``export-video`` doing their work) leaves no empty folder behind. The caller's atomic write
    (:func:`atomic_path`, :func:`atomic_write`, ...) creates them again when it writes ``path``.

    Raises:
        OutputError: as :func:`atomic_path` would raise it at the end (a file in the way of the
            folder, no permission, a read-only file system, ...).
    """
    target = Path(path)
    missing = [p for p in target.parents if not p.exists() and not p.is_symlink()]  # innermost first
    try:
        _make_folder(target)
        tmp = _temporary(target, None)
        try:
            os.close(_create(tmp))
        except OSError as err:
            raise cannot_write(target, err) from err
        _remove_quietly(tmp)
    finally:
        for folder in missing:
            try:
                folder.rmdir()
            except OSError:  # never made, or something else wrote into it meanwhile: left as it is
                break


@contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
    """Open ``path`` for writing atomically; yields the open file object.

    Args:
        path: the final file path.
        mode: ``"wb"`` (bytes) or ``"w"`` (UTF-8 text, ``\\n`` line endings).

    Example:
        >>> with atomic_write(tmp_dir / "run.json", "w") as f:  # doctest: +SKIP
        ...     f.write("{}")

    Raises:
        ValueError: ``mode`` is not ``"w"`` or ``"wb"``.
        OutputError: the file cannot be created, written or renamed.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w' or 'wb', got {mode!r}")
    target = Path(path)
    with _replacing(target, None, own=True) as tmp:
        try:
            fd = _create(tmp)
        except OSError as err:
            raise cannot_write(target, err) from err
        if mode == "w":
            f: IO[Any] = os.fdopen(fd, "w", encoding="utf-8", newline="\n")
        else:
            f = os.fdopen(fd, "wb")
        with f:  # closed (hence flushed) before atomic_path fsyncs and renames it
            yield f


def atomic_save(
    path: str | os.PathLike[str],
    write_fn: Callable[[Path], Any],
    suffix: str | None = None,
) -> Path:
    """Call ``write_fn(tmp_path)`` and rename the result onto ``path`` atomically.

    For libraries that insist on a file name (``cv2.imwrite``, ``np.save``).
    ``write_fn`` may return ``False`` to report failure (as ``cv2.imwrite`` does).

    Args:
        path: the final file path.
        write_fn: writes the file at the path it is given.
        suffix: suffix of the temporary file (default: that of ``path``).
    Returns:
        ``Path(path)``.
    Raises:
        OutputError: ``write_fn`` returned ``False``, created no file, or an
            ``OSError`` occurred.
    """
    target = Path(path)
    with atomic_path(target, suffix) as tmp:
        if write_fn(tmp) is False:
            raise OutputError(f"cannot write {target}: the encoder reported failure")
    return target


def atomic_dump(path: str | os.PathLike[str], dump: Callable[[IO[bytes]], Any]) -> Path:
    """``dump(buffer)`` writes the file's bytes to an in-memory buffer; they then go to ``path``
    as :func:`atomic_write` writes (a full disk is ``OutputError: cannot write ...: No space left
    on device``).

    For libraries whose own writing reports a full disk badly or not at all: ``cv2.imwrite``
    returns True on a truncated PNG, ``torch.save`` raises a ``RuntimeError`` about positions,
    ``np.save`` says "N requested and M written". The file's bytes are held in memory once.

    Returns:
        ``Path(path)``.
    Raises:
        OutputError: as :func:`atomic_write`.
    """
    buffer = io.BytesIO()
    try:
        dump(buffer)
    except OSError as err:  # what the library met writing the file's content is a fault of that file
        raise cannot_write(path, err) from err
    with atomic_write(path, "wb") as f:
        f.write(buffer.getbuffer())
    return Path(path)


def atomic_files(contents: Mapping[str | os.PathLike[str], bytes]) -> list[Path]:
    """Write several files as one: each to its temporary, all flushed to disk, and only then
    each renamed onto its target, so that a set of files that belong together (a report and its
    figures) is never half old, half new.

    What is guaranteed:

    * A fault while writing any (a full disk), or an exception of any kind (Ctrl-C's
      ``KeyboardInterrupt``, ``SystemExit``) before the renames, leaves every target as it was
      and removes the temporaries.
    * Once the renames have begun, they are finished: an exception that interrupts them
      (``KeyboardInterrupt`` from a Ctrl-C, ``SystemExit`` from a signal handler, each as often as
      it comes) is held until the last target is renamed and then raised, every target new. (A
      second one that lands in the very instructions that hold the first, within microseconds of
      it, is the one exception Python gives no way to defer: it leaves the targets renamed so far
      new and removes the other temporaries.)
    * A rename that fails of itself (``OSError``: a folder made at a target meanwhile, an I/O
      error; the targets are checked for folders before anything is written) puts the targets
      renamed before it back as they were, from hard links to their old files made before the
      renames (a target that did not exist is removed again), removes the temporaries left and
      raises :class:`OutputError` naming the target. Where a file system makes no hard links, a
      target renamed before the fault stays new.
    * A process killed outright (SIGKILL, a power cut) during the renames leaves those done new
      and the others old, with the hidden temporaries of the others and the hidden links to the
      old files (:func:`is_temporary`), which no folder listing that skips hidden files shows.

    Returns:
        the paths, in the order given.
    Raises:
        OutputError: as :func:`atomic_write`.
    """
    targets = [Path(p) for p in contents]
    for target in targets:  # a rename onto a folder fails after the others: find it before writing any
        if target.is_dir():
            raise OutputError(f"cannot write {target}: Is a directory")
    staged: list[tuple[Path, Path]] = []  # (temporary, target), each listed before its temporary is made
    try:
        for target, data in zip(targets, contents.values()):
            _make_folder(target)
            tmp = _temporary(target, None)
            staged.append((tmp, target))
            try:
                with os.fdopen(_create(tmp), "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
            except OSError as err:
                raise cannot_write(target, err) from err
            _set_permissions(tmp, target, own=True)
        old: dict[Path, Path | None] = {}  # target -> a hard link to the file it held (None: none made)
        try:
            for target in targets:
                if os.path.lexists(target):
                    old[target] = _linked(target)
            _rename_all(staged, old)  # in the try: interrupted before its renames begin, the temporaries go
        finally:
            for link in old.values():
                if link is not None:
                    _remove_quietly(link)
    except BaseException:
        for tmp, _ in staged:  # those renamed are gone already
            _remove_quietly(tmp)
        raise
    for folder in dict.fromkeys(target.parent for target in targets):
        _fsync_dir(folder)
    return targets


def _linked(target: Path) -> Path | None:
    """A hidden hard link beside ``target`` (named as :func:`_temporary` names them) to the file it
    names (a symbolic link itself, not the file it names), which keeps that file while a rename
    replaces ``target``; None where none can be made (a file system without hard links)."""
    link = _temporary(target, None)
    try:
        os.link(target, link, follow_symlinks=False)
    except (OSError, NotImplementedError):
        return None
    return link


def _rename_all(staged: list[tuple[Path, Path]], old: Mapping[Path, Path | None]) -> None:
    """Rename each temporary of ``staged`` onto its target, finishing the renames whatever
    interrupts them (:func:`atomic_files`): an exception that is not an ``OSError`` of a rename
    is held, the renames go on (a temporary that is gone was renamed), and it is raised at the end.
    A rename that fails puts the targets renamed before it back (``old``: the hard link to the file
    a target held, :func:`_linked`; a target absent from it held none, and is removed again)."""
    held: BaseException | None = None
    pending = list(staged)
    while pending:
        try:
            while pending:
                tmp, target = pending[0]
                if os.path.lexists(tmp):  # gone: the rename the interruption came after was done
                    try:
                        os.replace(tmp, target)
                    except OSError as err:
                        for rest, _ in pending:
                            _remove_quietly(rest)
                        for _, done in staged[: len(staged) - len(pending)]:  # as they were, where they can be
                            try:
                                if done not in old:
                                    done.unlink()
                                elif (link := old[done]) is not None:
                                    os.replace(link, done)
                            except OSError:
                                pass
                        raise cannot_write(target, err) from err
                pending.pop(0)
        except OutputError:
            raise
        except BaseException as err:  # Ctrl-C and the like: held until every file is renamed
            held = held or err
    if held is not None:
        raise held
