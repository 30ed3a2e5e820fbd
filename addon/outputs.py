"""Writing outputs: a file the user has is never replaced unless they asked for it, and
report values are made JSON-safe. No bpy."""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import shutil
import sys
import tempfile

import numpy as np

from .errors import SurveyError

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
             "validation.json", "validation.csv", "validation.png", "validation.html")


class StagedOutputs:
    """A job's outputs as one set: written into a staging folder beside ``out`` (same file
    system) and moved in by :meth:`commit` when all are complete, so that a job killed at any
    moment leaves no truncated file under a final name and no mix of two runs.

    Commit: a new ``out`` is the staging folder renamed. An existing ``out`` that holds
    nothing but a previous set (SET_NAMES) is exchanged with the staging folder in one
    atomic step where the system has one (Linux renameat2, macOS renamex_np), else by two
    renames; then the old set is deleted. An ``out`` with other files of the user's keeps
    them: the new files replace the old ones one by one (each atomically) and the old set's
    files the new set lacks are removed."""

    def __init__(self, out: str):
        self.out = os.path.abspath(out)
        parent = os.path.dirname(self.out)
        os.makedirs(parent, exist_ok=True)
        self.path = tempfile.mkdtemp(prefix=f".{os.path.basename(self.out)}.staging-",
                                     dir=parent)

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
        if not os.path.exists(self.out):
            os.rename(self.path, self.out)
            return
        present = [e for e in os.listdir(self.out) if not e.startswith(".")]
        if all(e in SET_NAMES for e in present):
            if not _exchange(self.path, self.out):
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
