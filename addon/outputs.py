"""Writing outputs: a file the user has is never replaced unless they asked for it, never a
truncated file under a final name (atomic_file), and report values are made JSON-safe.
No bpy."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import math
import os
import shutil
import stat
import sys
import tempfile
import uuid

import numpy as np

from .errors import SurveyError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

#: the refusal's default hint (the batch's wording; Blender's operators pass their own)
OVERWRITE_HINT = "Choose another output folder or pass --overwrite."


def check_new(path, overwrite: bool = False, what: str = "the output",
              hint: str = OVERWRITE_HINT, folder: bool = True) -> str:
    """``path`` as a str, once it is known that writing it replaces nothing the user did not
    ask to replace: SurveyError "<what> already exists." (naming the file, with ``hint``)
    when it exists and not ``overwrite``; with ``folder``, also when its folder does not
    exist (the caller does not make it)."""
    path = os.fspath(path)
    if os.path.lexists(path) and not overwrite:
        raise SurveyError(f"{what} already exists.", path, hint=hint)
    if folder and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
        raise SurveyError("the folder of this file does not exist.", path,
                          hint="Create the folder first or choose another location.")
    return path


@contextlib.contextmanager
def atomic_file(path, mode: str = "wb", **open_kwargs):
    """Write ``path`` as a whole or not at all: yields a file object (``open(..., mode,
    **open_kwargs)``: "wb", or "w"/"wt" with encoding, newline, errors) on a hidden temporary
    file in the same folder, ``.<name>.<random>.tmp`` (two writers never collide, a leftover
    is visibly temporary); on a normal exit it is flushed, fsynced (best effort), closed and
    moved onto ``path`` with os.replace, so that a process killed at any moment leaves the
    old file or the new one, complete. On an exception the temporary file is removed, the old
    file is untouched and the exception propagates.

    The new file has the permissions of a plain ``open(path, "w")``: those of the file it
    replaces, else 0o666 less the umask (not mkstemp's 0o600). A symbolic link at ``path``
    is replaced, not written through. OSErrors of creating the temporary file or of the
    move name ``path``, not the temporary file. The caller checks for an existing file
    (check_new)."""
    if set(mode) - set("wbt") or mode.count("w") != 1:
        raise ValueError(f"atomic_file writes a new file: mode 'w', 'wt' or 'wb', not "
                         f"{mode!r}")
    path = os.fspath(path)
    folder, name = os.path.split(os.path.abspath(path))
    tmp = os.path.join(folder, f".{name}.{uuid.uuid4().hex[:12]}.tmp")
    created = []

    def create(name, _flags):           # ours, not open's: O_EXCL, 0o666 less the umask
        fd = os.open(name, os.O_CREAT | os.O_EXCL | os.O_WRONLY | getattr(os, "O_BINARY", 0),
                     0o666)
        created.append(name)
        return fd

    try:
        try:
            f = open(tmp, mode, opener=create, **open_kwargs)  # f.name: the temporary path
        except OSError as err:
            if created:
                raise
            raise _naming(err, path) from None
        with f:
            yield f
            f.flush()
            with contextlib.suppress(OSError, AttributeError, ValueError):
                os.fsync(f.fileno())
        _keep_mode(path, tmp)
        try:
            os.replace(tmp, path)
        except OSError as err:
            raise _naming(err, path) from None
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                os.remove(tmp)
        raise


def _naming(err: OSError, path: str) -> OSError:
    """``err`` (same type, errno and message) naming ``path``."""
    try:
        return type(err)(err.errno, err.strerror, path)
    except Exception:   # pragma: no cover - an OSError subclass with other arguments
        return err


def _keep_mode(path: str, tmp: str) -> None:
    """``tmp`` gets the permission bits of the regular file at ``path``, if there is one."""
    try:
        st = os.stat(path, follow_symlinks=False)
        if stat.S_ISREG(st.st_mode):
            os.chmod(tmp, stat.S_IMODE(st.st_mode))
    except OSError:
        pass


def write_bytes_atomic(path, data: bytes) -> str:
    """``data`` written to ``path`` through atomic_file; returns the path as a str."""
    with atomic_file(path, "wb") as f:
        f.write(data)
    return os.fspath(path)


def write_text_atomic(path, text: str, encoding: str = "utf-8", newline: str | None = "\n") \
        -> str:
    """``text`` written to ``path`` through atomic_file (``newline="\\n"``: the same bytes on
    every system; None: os.linesep); returns the path as a str."""
    with atomic_file(path, "w", encoding=encoding, newline=newline) as f:
        f.write(text)
    return os.fspath(path)


def jsonable(obj):
    """A JSON-safe copy of ``obj``: dict keys as str, tuples and arrays as lists, numpy
    scalars as Python numbers and bools, NaN and ±inf as None (JSON has no NaN); other
    values as they are (json refuses what it cannot write)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


#: Every file name a job may write into its output folder: the set that replaces the last
#: run's as a whole (addon.pipeline.JobOptions.output_names gives one job's).
SET_NAMES = ("model.blend", "temperature.exr", "model.glb", "report.json", "colourbar.png",
             "rois.csv", "rois.json", "viewer.html", "ortho.tif", "ortho.png", "points.ply",
             "validation.json", "validation.csv", "validation.png", "validation.html",
             "report.html", "report.pdf")


class StagedOutputs:
    """A job's outputs as one set: written into a staging folder beside ``out`` (same file
    system) and moved in by :meth:`commit` when all are complete, so that a job killed at any
    moment leaves ``out`` with the last complete set or the new one, whole: no truncated file
    under a final name and no mix of two runs.

    Commit: a new ``out`` is the staging folder renamed. An existing ``out`` is exchanged with
    the staging folder in one atomic step where the system has one (Linux renameat2, macOS
    renamex_np), the user's own files in it (anything not in SET_NAMES, hidden ones and
    folders too) first hard-linked into the staging folder so that they stay; then the old set
    is deleted. Where that cannot be done (no exchange, or no hard links on that file system):
    an ``out`` with nothing of the user's is replaced by two renames, one with the user's files
    is updated file by file (each atomically; a kill between two leaves a mix).

    A killed job leaves its staging folder (hidden: ``.<out>.staging-*``) beside ``out``; the
    next StagedOutputs of the same ``out`` removes those no live job holds (a lock on the
    folder, released when its process ends; not on Windows, where they stay)."""

    def __init__(self, out: str):
        self.out = os.path.abspath(out)
        parent = os.path.dirname(self.out)
        os.makedirs(parent, exist_ok=True)
        prefix = f".{os.path.basename(self.out)}.staging-"
        _remove_stale(parent, prefix, self.out)
        for _ in range(100):
            self.path = tempfile.mkdtemp(prefix=prefix, dir=parent)
            _as_made_by_user(self.path)         # a new ``out`` is this folder renamed
            self._lock = _lock(self.path)
            if self._lock is not False:         # ours (or no locks here)
                break                           # else another job's cleanup took it: again

    def final(self, value):
        """``value`` with every staged path in it (strings, nested in dicts and lists)
        turned into the path it will have after commit."""
        if isinstance(value, str):
            if value == self.path or value.startswith(self.path + os.sep):
                return self.out + value[len(self.path):]
            return value
        if isinstance(value, dict):
            return {k: self.final(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return type(value)(self.final(v) for v in value)
        return value

    def commit(self) -> None:
        try:
            self._commit()
        finally:
            self._release()

    def _commit(self) -> None:
        if not os.path.exists(self.out):
            os.rename(self.path, self.out)
            return
        present = os.listdir(self.out)
        keep = [e for e in present if e not in SET_NAMES]
        if _link_into(self.out, keep, self.path):
            try:
                shutil.copymode(self.out, self.path)    # the folder keeps its permissions
            except OSError:
                pass
            if _exchange(self.path, self.out):
                for name in os.listdir(self.path):      # what the user added meanwhile
                    if name not in SET_NAMES and name not in keep:
                        try:
                            os.rename(os.path.join(self.path, name),
                                      os.path.join(self.out, name))
                        except OSError:
                            pass
                shutil.rmtree(self.path, ignore_errors=True)    # the old set
                return
            _unlink_all(self.path, keep)
        if not keep:
            old = self.path + ".old"
            os.rename(self.out, old)
            os.rename(self.path, self.out)
            self.path = old
            shutil.rmtree(self.path, ignore_errors=True)
            return
        new = os.listdir(self.path)
        for name in new:
            os.replace(os.path.join(self.path, name), os.path.join(self.out, name))
        for name in present:
            if name in SET_NAMES and name not in new:
                os.remove(os.path.join(self.out, name))
        shutil.rmtree(self.path, ignore_errors=True)

    def discard(self) -> None:
        """The staging folder and what it holds are removed; ``out`` is untouched."""
        shutil.rmtree(self.path, ignore_errors=True)
        self._release()

    def _release(self) -> None:
        if _held(self._lock):
            os.close(self._lock)
        self._lock = None


def _as_made_by_user(folder: str) -> None:
    """Give a folder from mkdtemp (0o700) the mode os.makedirs would: 0o777 less the umask."""
    mask = os.umask(0)
    os.umask(mask)
    try:
        os.chmod(folder, 0o777 & ~mask)
    except OSError:
        pass


def _lock(path: str):
    """A descriptor of folder ``path`` holding an exclusive lock on it; False where another
    process holds it or ``path`` is gone or replaced; None where there are no such locks
    (Windows, some network file systems)."""
    if fcntl is None:
        return None
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return False
    except OSError:
        os.close(fd)
        return None
    try:
        if os.path.samestat(os.fstat(fd), os.stat(path)):
            return fd
    except OSError:
        pass
    os.close(fd)
    return False


def _held(lock) -> bool:
    """Whether ``lock`` (what _lock returned) is a descriptor holding the lock."""
    return type(lock) is int


def _remove_stale(parent: str, prefix: str, out: str) -> None:
    """The staging folders of ``out`` left by jobs that were killed (those whose lock can be
    had) are removed; the old set a two-rename commit moved aside stays while ``out`` does
    not exist (it is the last complete set)."""
    try:
        names = [n for n in os.listdir(parent) if n.startswith(prefix)]
    except OSError:
        return
    for name in names:
        path = os.path.join(parent, name)
        if name.endswith(".old") and not os.path.exists(out):
            continue
        fd = _lock(path)
        if not _held(fd):
            continue
        try:
            shutil.rmtree(path, ignore_errors=True)
        finally:
            os.close(fd)


def _link_into(src: str, names, dst: str) -> bool:
    """Hard links in ``dst`` to ``names`` of ``src`` (folders as folders of links, symbolic
    links as they are); False, with none of them left in ``dst``, where that fails."""
    made = []
    try:
        for name in names:
            s, d = os.path.join(src, name), os.path.join(dst, name)
            if os.path.lexists(d):
                return False
            made.append(name)
            if os.path.isdir(s) and not os.path.islink(s):
                shutil.copytree(s, d, symlinks=True, copy_function=os.link)
            else:
                os.link(s, d, follow_symlinks=False)
        made = []
        return True
    except (OSError, NotImplementedError):
        return False
    finally:
        _unlink_all(dst, made)


def _unlink_all(folder: str, names) -> None:
    for name in names:
        p = os.path.join(folder, name)
        if os.path.isdir(p) and not os.path.islink(p):
            shutil.rmtree(p, ignore_errors=True)
        elif os.path.lexists(p):
            os.remove(p)


def _exchange(a: str, b: str) -> bool:
    """Swaps two folders in one atomic step; False where the system cannot."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if sys.platform.startswith("linux") and hasattr(libc, "renameat2"):
            at_fdcwd, rename_exchange = -100, 2
            return libc.renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b),
                                  rename_exchange) == 0
        if sys.platform == "darwin" and hasattr(libc, "renamex_np"):
            rename_swap = 2
            return libc.renamex_np(os.fsencode(a), os.fsencode(b), rename_swap) == 0
    except (OSError, AttributeError, TypeError):
        pass
    return False
