"""Atomic file writes: a reader never sees a half-written output.

Every output of the project goes through this module. The data is written to a
hidden temporary file in the *same directory* as the target (so the final
``os.replace`` is a rename within one file system, hence atomic), flushed and
``fsync``-ed, then renamed onto the target. If anything fails, the temporary
file is removed and the target is left as it was (absent, or the old version).

Temporary names start with ``.`` (``.<stem>.tmp-<random><suffix>``) so folder
listings that skip hidden files never pick them up.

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
    On a normal exit the file is ``fsync``-ed and renamed onto ``path``; on an
    exception it is deleted and the exception propagates (``OSError`` turned
    into :class:`OutputError`). Missing parent directories are created.

    Args:
        path: the final file path.
        suffix: suffix of the temporary file (default: the suffix of ``path``),
            for libraries that choose the format from the file name.

    Raises:
        OutputError: the directory cannot be created, the writer did not create
            the file, or the rename/fsync failed.
    """
    target = Path(path)
    tmp = _temporary(target, suffix)
    _make_folder(target)
    try:
        yield tmp
        if not tmp.exists():
            raise OutputError(f"cannot write {target}: the writer produced no file")
        _fsync_file(tmp)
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
    with atomic_path(target) as tmp:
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
