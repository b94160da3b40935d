"""Atomic output files, for every writer in the project.

Every result is written to a temporary file in the target folder and renamed
into place (``os.replace``), so a reader never sees a half-written file, an
interrupted run leaves the old file intact, and a failed write leaves no
temporary file behind.

HDF5 files are built in memory and written as one byte string (:func:`write_h5`,
:func:`h5_image`): the HDF5 library never writes to disk itself, so a full disk (or a
file-size limit) is one ``OSError`` naming the file at Python's write, never HDF5's
failed flushes from object destructors, which h5py can only print and which ended in a
segmentation fault (issue 27 item 3).

A folder of outputs that must be one consistent run (the slope's ``--out``)
is written with :func:`atomic_folder`: into a fresh staging folder beside it,
swapped in for the old folder only when every file is written.  A process
killed outright (SIGKILL) can leave a staging folder behind; the next
:func:`atomic_folder` on the same path removes it (:func:`remove_leftovers`).
"""

from __future__ import annotations

import ctypes
import errno
import itertools
import json
import os
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np


@contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path next to ``path``; rename it to ``path`` on success.

    On an exception the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        with _ctrl_c_held():  # a Ctrl-C between creating and tracking it would leak the file
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            except OSError as exc:  # name the file the caller asked for, not the temporary
                raise OSError(exc.errno, exc.strerror, str(path)) from None
            os.close(fd)
        yield Path(tmp)
        with _ctrl_c_held():
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def _ctrl_c_held():
    """Hold SIGINT for a few system calls; a Ctrl-C meanwhile arrives right after them.

    The SIGINT handler is swapped for one that only notes the signal, and the signal is
    raised again once the old handler is back.  (Blocking SIGINT with ``pthread_sigmask``
    held it for the calling thread only: a Ctrl-C is sent to the process, the kernel gave
    it to another thread when the process had one, and Python raised KeyboardInterrupt
    inside the region anyway; tests/test_atomic.py failed about one run in four.)  Python
    runs signal handlers in the main thread only, so elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            signal.raise_signal(signal.SIGINT)


def probe_folder(folder: str | os.PathLike) -> None:
    """Create a temporary file in ``folder``, rename it and remove it, as the writers
    do; raises the OSError of a step that fails.  The only check that also holds for
    root (``os.access`` says yes to root everywhere, even on a read-only mount)."""
    fd, tmp = tempfile.mkstemp(prefix=".twoscale-probe.", suffix=".tmp", dir=folder)
    os.close(fd)
    moved = f"{tmp}.renamed"
    try:
        os.replace(tmp, moved)
    finally:
        for name in (tmp, moved):
            Path(name).unlink(missing_ok=True)


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Call ``write(tmp)`` on a temporary path next to ``path``, then rename it onto ``path``."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; a failed write (a full disk) is an OSError
    naming ``path``, and leaves ``path`` as it was and no temporary file."""
    with atomic_path(path) as tmp:
        try:
            tmp.write_bytes(data)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


_IN_MEMORY = itertools.count()


def h5_image(fill, **kwargs) -> bytes:
    """The bytes of the HDF5 file that ``fill(f)`` writes into an ``h5py.File`` ``f``
    (``kwargs``: the File's options, e.g. ``track_order=True``).

    The file lives in memory (HDF5's core driver without a backing store), so nothing
    is written to disk here; the bytes equal those of the same file written on disk.
    The file is closed (every object in it with it) before this returns or raises.
    """
    import h5py

    name = f"twoscale-in-memory-{os.getpid()}-{next(_IN_MEMORY)}.h5"
    f = h5py.File(name, "w", driver="core", backing_store=False, **kwargs)
    try:
        fill(f)
        f.flush()
        return f.id.get_file_image()
    finally:
        f.close()


def write_h5(path: str | os.PathLike, fill, **kwargs) -> Path:
    """Write the HDF5 file ``fill(f)`` makes (:func:`h5_image`) to ``path`` atomically."""
    return write_bytes(path, h5_image(fill, **kwargs))


def _json_default(v):
    """numpy scalars and arrays, and paths, as plain JSON values."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


def write_json(path: str | os.PathLike, obj, *, sort_keys: bool = False) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically (numpy values allowed)."""
    text = json.dumps(obj, indent=2, sort_keys=sort_keys, default=_json_default)
    return write_text(path, text + "\n")


def save_figure(fig, path: str | os.PathLike, *, dpi: int = 150, metadata=None) -> Path:
    """Save a matplotlib figure atomically (format from the suffix, PNG by default), close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight", metadata=metadata)
    finally:
        plt.close(fig)
    return path


_STAGE, _OLD = "partial", "old"


def _sibling_name(path: Path, kind: str) -> str:
    return f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.{kind}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def leftovers(path: str | os.PathLike) -> list[Path]:
    """Staging and old folders beside ``path`` left by killed writers (dead process ids)."""
    path = Path(path)
    found = []
    for p in path.parent.glob(f".{path.name}.*.*.*"):
        parts = p.name[len(path.name) + 2 :].split(".")
        if len(parts) == 3 and parts[2] in (_STAGE, _OLD) and parts[0].isdigit():
            if not _pid_alive(int(parts[0])):
                found.append(p)
    return sorted(found)


def remove_leftovers(path: str | os.PathLike) -> list[Path]:
    """Remove :func:`leftovers` of ``path``; returns what was removed."""
    found = leftovers(path)
    for p in found:
        shutil.rmtree(p, ignore_errors=True)
    return found


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    rc = renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(stage: Path, path: Path) -> None:
    """Put the folder ``stage`` at ``path``; an existing ``path`` is removed."""
    if not path.exists():
        os.rename(stage, path)
        return
    if _exchange(stage, path):
        shutil.rmtree(stage)  # now the old folder
        return
    old = path.parent / _sibling_name(path, _OLD)
    os.rename(path, old)
    os.rename(stage, path)
    shutil.rmtree(old)


@contextmanager
def atomic_folder(path: str | os.PathLike):
    """Yield a fresh staging folder beside ``path``; on success it replaces ``path``.

    Readers of ``path`` see the old folder or the new one, never a mix: on
    Linux the two are exchanged in one rename; elsewhere ``path`` is missing
    for the moment between two renames.  On an exception (Ctrl-C included)
    the staging folder is removed and ``path`` is untouched.  Leftovers of
    killed earlier writers are removed first.
    """
    path = Path(os.path.realpath(path))  # "." and a symlinked folder: the real folder
    if Path.cwd() == path or path in Path.cwd().parents:
        raise OSError(errno.EBUSY, "cannot replace the current folder or one above it", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_leftovers(path)
    stage = path.parent / _sibling_name(path, _STAGE)
    stage.mkdir()
    try:
        yield stage
        _swap_in(stage, path)
    except OSError as exc:  # a full disk: name the file as it would have been, not the stage
        shutil.rmtree(stage, ignore_errors=True)
        name = exc.filename
        if name is not None and Path(name).is_relative_to(stage):
            where = str(path / Path(name).relative_to(stage))
            raise OSError(exc.errno, exc.strerror, where) from None
        raise
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
