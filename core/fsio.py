"""Writing into folders a stranger may have prepared: never through a link, never half-written, and
never losing a finished file to a second process writing beside it.

Every file quadpend writes goes through here:

* :func:`out_folder` makes (or checks) a destination folder and refuses one that is a symbolic link,
  or that holds a link on the way down from the folder the user named (``--out``);
* :func:`write_bytes` / :func:`write_text` / :func:`replacing` write to a fresh temporary file created
  in the destination folder and ``os.replace`` it onto the name: a link already planted at the name
  is replaced (the link itself, never what it points at), and a reader never sees half a file;
* :func:`locked` holds an advisory lock on the folder (``<folder>/.quadpend.lock``, opened without
  following a link) while a writer reads, merges and replaces what another process may write too.

The checks guard against links and files that are already there when quadpend starts (a planted
``--out``); they do not defend against another process of the same user racing to swap folders while
a write is under way.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

#: the lock file each written folder holds (empty; an advisory lock is taken on it)
LOCK_NAME = ".quadpend.lock"
#: the longest path, and the longest single name in it, that quadpend writes (POSIX's usual limits)
MAX_PATH_BYTES = 4096
MAX_NAME_BYTES = 255


class OutputError(OSError):
    """A destination that quadpend will not write to; ``str()`` is one line naming it and why."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "cannot write here"


def check_path_text(path: str | os.PathLike, what: str = "--out") -> Path:
    """``path`` as a Path if the OS can hold it: no NUL, no lone surrogate, no name over 255 bytes and
    at most 4096 bytes in all; else :class:`OutputError` naming ``what``. The path is normalised
    lexically (``o/sub/..`` is ``o``, ``o/./`` is ``o``), as a shell's ``cd`` reads it: what is then
    checked for links is what is written to (a ``..`` after a link would otherwise escape the check)."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if not text:
        raise OutputError(f"{what}: an empty path")
    if "\0" in text:
        raise OutputError(f"{what} {text!r}: holds a NUL character")
    try:
        raw = text.encode("utf-8")
    except UnicodeEncodeError:
        raise OutputError(f"{what} {text!r}: not valid text (a lone surrogate)") from None
    if len(raw) > MAX_PATH_BYTES:
        raise OutputError(f"{what}: a path of {len(raw)} bytes; at most {MAX_PATH_BYTES}")
    for part in Path(text).parts:
        if len(part.encode("utf-8")) > MAX_NAME_BYTES:
            raise OutputError(
                f"{what}: the name {part[:40]!r}... is {len(part.encode())} bytes long; "
                f"at most {MAX_NAME_BYTES} per folder or file name"
            )
    return Path(os.path.normpath(text))


_UMASK: list[int] = []


def _umask() -> int:
    """The process' umask (read once: reading it means setting it)."""
    if not _UMASK:
        mask = os.umask(0o022)
        os.umask(mask)
        _UMASK.append(mask)
    return _UMASK[0]


def _refuse_link(p: Path, what: str) -> None:
    if p.is_symlink():
        try:
            target = os.readlink(p)
        except OSError:
            target = "?"
        raise OutputError(
            f"{what} {p}: is a symbolic link (to {target}); quadpend does not write through links: name the real folder"
        )


def out_folder(root: str | os.PathLike, *parts: str, what: str = "--out") -> Path:
    """The folder ``root/parts...``, created if missing (with its parents), after checking that
    neither ``root`` nor any of ``parts`` below it is a symbolic link or a file (what ``root`` sits
    in is the user's to choose). Returns the path; raises :class:`OutputError`."""
    root = check_path_text(root, what)
    folder = root
    for p in (root, *[root.joinpath(*parts[: i + 1]) for i in range(len(parts))]):
        folder = p
        _refuse_link(p, what)
        if p.exists() and not p.is_dir():
            raise OutputError(f"{what} {p}: exists and is not a folder")
        try:
            p.mkdir(parents=True, exist_ok=True)
        except FileExistsError:  # a link or a file appeared meanwhile
            _refuse_link(p, what)
            raise OutputError(f"{what} {p}: exists and is not a folder") from None
        except OSError as e:
            raise OutputError(f"{what} {p}: cannot create it ({e.strerror or e})") from None
        _refuse_link(p, what)
    return folder


def _check_destination(path: Path) -> None:
    """``path``'s folder exists and is no link; ``path`` is not a folder (a link there is fine: it is
    replaced, not followed)."""
    _refuse_link(path.parent, "folder")
    if not path.parent.is_dir():
        raise OutputError(f"{path.parent}: not a folder")
    if path.is_dir() and not path.is_symlink():
        raise OutputError(f"{path}: is a folder, where quadpend writes a file; move it away")


def remove_file(path: Path) -> bool:
    """Remove ``path`` if it is a file or a link (the link itself, never what it points to); a folder
    or nothing there is left alone. Returns whether something was removed."""
    try:
        if path.is_symlink() or path.is_file():
            os.unlink(path)
            return True
    except FileNotFoundError:
        pass
    return False


def _owner_tag() -> str:
    """``<host hash>-<pid>``: who writes a temporary file (so a later run can tell a killed writer's
    leftovers from a live one's, also on a folder shared between machines)."""
    import hashlib
    import socket

    return f"{hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]}-{os.getpid()}"


_OWNER = _owner_tag()
_STALE = re.compile(r"^\..+\.([0-9a-f]{8})-(\d+)\.[^.]+\.tmp(\.\w+)?$")


def remove_stale_temporaries(folder: Path) -> int:
    """Remove the temporary files (:class:`Staged`) in ``folder`` that a process of this machine
    left when it was killed (its pid is gone); returns how many. A live writer's, another machine's
    and anything else are left alone. Call it holding the folder's :func:`locked`."""
    host = _OWNER.split("-")[0]
    n = 0
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for e in entries:
        m = _STALE.match(e.name)
        if not m or m.group(1) != host or not e.is_file(follow_symlinks=False):
            continue
        pid = int(m.group(2))
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
            continue  # alive (or another user's process of that pid): not ours to remove
        except ProcessLookupError:
            pass
        except (PermissionError, OverflowError):
            continue
        with contextlib.suppress(OSError):
            os.unlink(e.path)
            n += 1
    return n


class Staged:
    """A temporary file beside ``path`` (``.tmp``: its path, created empty and owned by this process);
    :meth:`commit` moves it onto ``path`` (``os.replace``), :meth:`discard` removes it."""

    def __init__(self, path: str | os.PathLike, suffix: str = ""):
        self.path = Path(path)
        _check_destination(self.path)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{self.path.name[:100]}.{_OWNER}.", suffix=f".tmp{suffix}", dir=self.path.parent
        )
        try:  # mkstemp makes it private (0600); the file it becomes gets the usual mode (0666 less the umask)
            os.fchmod(fd, 0o666 & ~_umask())
        except (AttributeError, OSError):  # (no fchmod on Windows)
            pass
        finally:
            os.close(fd)
        self.tmp = Path(tmp)

    def commit(self) -> Path:
        os.replace(self.tmp, self.path)
        return self.path

    def discard(self) -> None:
        with contextlib.suppress(OSError):
            os.unlink(self.tmp)


@contextlib.contextmanager
def replacing(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary file's path beside ``path`` (ending in ``suffix``, e.g. ``.npz`` for writers
    that add one), then ``os.replace`` it onto ``path`` when the block finishes; on an exception the
    temporary file is removed and ``path`` is left as it was."""
    staged = Staged(path, suffix)
    try:
        yield staged.tmp
        staged.commit()
    except BaseException:
        staged.discard()
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (a temporary file in its folder, then ``os.replace``)."""
    path = Path(path)
    with replacing(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def read_bytes_capped(path: str | os.PathLike, max_bytes: int, what: str = "file", follow_links: bool = False) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (its size checked before it is read; a
    FIFO, a device or a folder is refused without blocking), read without following a link at its
    name unless ``follow_links``; OSError (an :class:`OutputError` for what is refused) otherwise."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | (0 if follow_links else getattr(os, "O_NOFOLLOW", 0))
    try:
        fd = os.open(path, flags)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise OutputError(f"{what} {path}: is a symbolic link") from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"{what} {path}: not a regular file")
        if st.st_size > max_bytes:
            raise OutputError(f"{what} {path}: {st.st_size} bytes; at most {max_bytes}")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise OutputError(f"{what} {path}: more than {max_bytes} bytes")
    return data


@contextlib.contextmanager
def locked(folder: str | os.PathLike) -> Iterator[None]:
    """Hold the advisory lock of ``folder`` (its ``.quadpend.lock``, created if missing, never through
    a link) for the block: writers of one folder in different processes take turns."""
    path = Path(folder) / LOCK_NAME
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as e:
        if e.errno != errno.ELOOP:
            raise OutputError(f"{path}: cannot open the folder's lock ({e.strerror or e})") from None
        # a link planted at the lock's name: nobody can hold a lock through it; replace the link (never
        # what it points at) with a lock file of our own
        with replacing(path):
            pass
        try:
            fd = os.open(path, flags, 0o644)
        except OSError as e2:
            raise OutputError(f"{path}: cannot open the folder's lock ({e2.strerror or e2})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OutputError(f"{path}: not a regular file")
        _lock(fd)
        try:
            yield
        finally:
            _unlock(fd)
    finally:
        os.close(fd)


if sys.platform != "win32":
    import fcntl

    def _lock(fd: int) -> None:
        fcntl.flock(fd, fcntl.LOCK_EX)

    def _unlock(fd: int) -> None:
        fcntl.flock(fd, fcntl.LOCK_UN)
else:  # Windows
    import msvcrt

    def _lock(fd: int) -> None:
        while True:
            try:
                msvcrt.locking(fd, msvcrt.LK_LOCK, 1)
                return
            except OSError:  # LK_LOCK gives up after 10 s: keep waiting
                continue

    def _unlock(fd: int) -> None:
        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)


#: the longest run, sweep or spec name (it becomes a file or folder name, with suffixes added)
MAX_NAME_CHARS = 100


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a file or folder quadpend writes (None: it can). A name is 1 to 100
    characters of printable text (letters of any script, digits, spaces inside, punctuation), with no
    path separator, no control or format character (a trailing newline included), no lone surrogate,
    not ``.``/``..`` and not starting with ``.`` (quadpend's own hidden files) or a space."""
    import unicodedata

    if not isinstance(name, str) or not name:
        return "a name must be a non-empty text"
    if len(name) > MAX_NAME_CHARS:
        return f"a name is used as a file name: at most {MAX_NAME_CHARS} characters, got {len(name)}"
    if "/" in name or "\\" in name:
        return "a name is used as a file name: no path separators (/ or \\)"
    bad = next((c for c in name if unicodedata.category(c)[0] == "C"), None)
    if bad is not None:
        return f"a name is used as a file name: no control or unprintable characters (found {bad!r})"
    if name.startswith(".") or name != name.strip():
        return "a name is used as a file name: no leading '.', no leading or trailing spaces"
    return None


def save_npz(path: str | os.PathLike, **arrays) -> Path:
    """``numpy.savez`` to ``path`` atomically (no pickled objects: ``allow_pickle`` stays off when read)."""
    import numpy as np

    with replacing(path, ".npz") as tmp:
        np.savez(tmp, **arrays)
    return Path(path)
