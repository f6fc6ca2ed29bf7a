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
"""

from __future__ import annotations

import io
import os
import re
import secrets
import stat
from collections.abc import Callable, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import IO, Any

from tcstereo_cli.errors import OutputError

__all__ = ["atomic_dump", "atomic_files", "atomic_path", "atomic_save", "atomic_write", "cannot_write", "check_writable",
           "is_temporary"]


#: the names :func:`atomic_path` gives its temporaries: ``.<stem>.tmp-<8 hex digits><suffix>``
_TEMPORARY = re.compile(r"^\..+\.tmp-[0-9a-f]{8}(\.[A-Za-z0-9]+)?$")


def is_temporary(name: str) -> bool:
    """Whether a file name is that of an atomic write's temporary (one a killed process left)."""
    return _TEMPORARY.match(name) is not None


def cannot_write(target: str | Path, err: OSError) -> OutputError:
    """The one-line :class:`OutputError` for ``target`` that ``err`` stopped: ``"cannot write
    OUT/disp/000012.png: No space left on device"``."""
    return OutputError(f"cannot write {target}: {err.strerror or err}")


def _make_folder(target: Path) -> None:
    """Create the folder of ``target`` and those missing above it.

    Raises:
        OutputError: ``cannot write v.mp4/x.ply: v.mp4 is a file, not a folder`` when a file
            stands where a folder of the path should be; ``cannot write ...: <reason>`` for
            other faults.
    """
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        blocker = next((p for p in reversed(target.parents) if p.exists() and not p.is_dir()), None)
        if blocker is not None:
            raise OutputError(f"cannot write {target}: {blocker} is a file, not a folder") from err
        raise cannot_write(target, err) from err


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
    each renamed onto its target. A fault while writing any (a full disk) leaves every target
    as it was, so a set of files that belong together (a report and its figures) is never
    half old, half new.

    Returns:
        the paths, in the order given.
    Raises:
        OutputError: as :func:`atomic_write`.
    """
    for path in contents:  # a rename onto a folder fails after the others: find it before writing any
        if Path(path).is_dir():
            raise OutputError(f"cannot write {path}: Is a directory")
    with ExitStack() as stack:
        for path, data in contents.items():
            f = stack.enter_context(atomic_write(path, "wb"))
            try:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            except OSError as err:
                raise cannot_write(path, err) from err
    return [Path(p) for p in contents]
