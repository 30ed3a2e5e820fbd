"""Finding a survey image's file in an image folder.

Survey files name images as the reconstruction saw them (``images/DJI_0001_T.JPG``); the
folder a user points at may hold them flat, or as radiometric TIFFs with the same stem.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field

from ..errors import SurveyError

IMAGE_EXTS = (".tif", ".tiff", ".jpg", ".jpeg", ".png", ".exr", ".bmp")


def find_image(image_dir: str | None, name: str) -> str | None:
    """The file for survey image ``name`` in ``image_dir``: the relative path as written, then
    its base name, then any file with the same stem (case-insensitive) and an image
    extension. None when there is none, and for a name that would leave the folder (absolute,
    a drive, a ``..`` component: the readers refuse those, see
    addon.cameras.network.check_image_name)."""
    if not image_dir:
        return None
    rel = name.replace("\\", "/")
    parts = [p for p in rel.split("/") if p not in ("", ".")]
    if not parts or ".." in parts or rel.startswith("/") or (len(rel) > 1 and rel[1] == ":"):
        return None
    for cand in (os.path.join(image_dir, *parts), os.path.join(image_dir, parts[-1])):
        if os.path.isfile(cand):
            return cand
    stem = os.path.splitext(parts[-1])[0].lower()
    try:
        index = _stem_index(os.path.abspath(image_dir), os.stat(image_dir).st_mtime_ns)
    except OSError:
        return None
    return index.get(stem)


@functools.lru_cache(maxsize=8)
def _stem_index(image_dir: str, _mtime_ns: int) -> dict[str, str]:
    """lower-case stem -> path for the image files of a folder (first in name order)."""
    index: dict[str, str] = {}
    for e in sorted(os.listdir(image_dir)):
        base, ext = os.path.splitext(e)
        if ext.lower() in IMAGE_EXTS and base.lower() not in index:
            path = os.path.join(image_dir, e)
            if os.path.isfile(path):
                index[base.lower()] = path
    return index


# --------------------------------------------------------------------------------------
# Radiometric TIFFs for a camera network

#: Suffixes that thermal exports add to (or that survey names carry beyond) the shared stem;
#: lower case, stripped from the end one at a time.
RADIOMETRIC_SUFFIXES = ("-radiometric", "_radiometric", " radiometric", "_rad", "_r", "-r",
                        "_t", "-t", "_ir", "-ir", "_thermal", "-thermal", "_tir", "-tir")
#: Suffixes of per-image mask files (``DJI_0001_T_mask.png``).
MASK_SUFFIXES = ("_mask", "-mask", ".mask", " mask") + RADIOMETRIC_SUFFIXES
MASK_EXTS = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg")


@dataclass
class ImageMatch:
    """Which file each view uses, and what was left over."""

    paths: dict[str, str]  # View.name -> TIFF path
    missing: list[str]  # view names without a TIFF (ambiguous ones included)
    unused: list[str]  # files in the folder that no camera uses (ambiguous ones included)
    ambiguous: dict[str, list[str]] = field(default_factory=dict)  # view name -> candidates
    image_dir: str = ""

    def report(self) -> list[str]:
        """Human lines: counts, then each ambiguous, missing and unused item."""
        lines = [f"{len(self.paths)} images matched to files in {self.image_dir}"
                 f"; {len(self.missing)} without a file; {len(self.unused)} files unused."]
        for name, cands in self.ambiguous.items():
            lines.append(f"ambiguous: image '{name}' could be any of "
                         + ", ".join(os.path.basename(c) for c in cands)
                         + " (not guessed: rename the files or the images).")
        for name in self.missing:
            if name not in self.ambiguous:
                lines.append(f"no file for image '{name}'.")
        for p in self.unused:
            lines.append(f"no camera uses {os.path.basename(p)}.")
        return lines


def _strip_chain(stem: str, suffixes: tuple[str, ...]) -> list[str]:
    """[stem, stem minus its last known suffix, ...] in lower case; never empty stems."""
    s = stem.lower()
    out = [s]
    while True:
        for suf in suffixes:
            if s.endswith(suf) and len(s) > len(suf):
                s = s[: -len(suf)]
                out.append(s)
                break
        else:
            return out


def _split_name(name: str) -> tuple[list[str], str]:
    """(folders, stem) of a survey image name."""
    parts = [p for p in name.replace("\\", "/").split("/") if p not in ("", ".")]
    base = parts[-1] if parts else name
    stem = base.rsplit(".", 1)[0] if "." in base.lstrip(".") else base
    return parts[:-1], stem


def _view_names(network) -> list[str]:
    views = getattr(network, "views", network)
    return [v if isinstance(v, str) else v.name for v in views]


#: Extensions of radiometric JPEGs (FLIR and DJI R-JPEGs; their content says which).
JPEG_EXTS = (".jpg", ".jpeg")


def _norm_exts(exts) -> tuple[str, ...]:
    return tuple(("." + e.lstrip(".")).lower() for e in exts)


def _list_files(folder: str, exts: tuple[str, ...], keep=None) -> list[str]:
    try:
        entries = sorted(os.listdir(folder))
    except OSError:
        return []
    return [os.path.join(folder, e) for e in entries
            if os.path.splitext(e)[1].lower() in exts and os.path.isfile(os.path.join(folder, e))
            and (keep is None or keep(os.path.join(folder, e)))]


def _subfolder(root: str, folders: list[str]) -> str | None:
    """root/folders..., each level found case-insensitively."""
    cur = root
    for part in folders:
        if part == "..":
            return None
        try:
            entries = os.listdir(cur)
        except OSError:
            return None
        exact = [e for e in entries if e == part]
        loose = exact or [e for e in entries if e.lower() == part.lower()]
        if len(loose) != 1 or not os.path.isdir(os.path.join(cur, loose[0])):
            return None
        cur = os.path.join(cur, loose[0])
    return cur


def _match(names: list[str], folder: str, exts: tuple[str, ...], suffixes: tuple[str, ...],
           keep=None) -> ImageMatch:
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise SurveyError("the image folder does not exist.", folder,
                          hint="Give the folder that holds the radiometric images.")
    files = _list_files(folder, exts, keep)
    paths: dict[str, str] = {}
    ambiguous: dict[str, list[str]] = {}
    used: set[str] = set()

    # 1. The relative path as written (images/IR_0001.jpg -> folder/images/IR_0001.tif).
    split = {n: _split_name(n) for n in names}
    for n in names:
        dirs, stem = split[n]
        if not dirs:
            continue
        sub = _subfolder(folder, dirs)
        if sub is None:
            continue
        cands = [p for p in _list_files(sub, exts, keep)
                 if os.path.splitext(os.path.basename(p))[0].lower() == stem.lower()]
        if len(cands) == 1 and cands[0] not in used:
            paths[n] = cands[0]
            used.add(cands[0])
        elif len(cands) > 1:
            ambiguous[n] = cands

    # 2. Base stems in the folder, case-insensitive, then with suffixes added or dropped:
    #    level = number of suffixes stripped (view + file). At each level a view and a file
    #    match only when each is the other's only candidate; anything else is ambiguous and
    #    is left out of later levels (never guessed).
    index: dict[str, list[tuple[str, int]]] = {}
    for p in files:
        if p in used:
            continue
        stem = os.path.splitext(os.path.basename(p))[0]
        for j, key in enumerate(_strip_chain(stem, suffixes)):
            index.setdefault(key, []).append((p, j))
    score: dict[str, dict[str, int]] = {}
    for n in names:
        if n in paths or n in ambiguous:
            continue
        best: dict[str, int] = {}
        for i, key in enumerate(_strip_chain(split[n][1], suffixes)):
            for p, j in index.get(key, ()):
                if i + j < best.get(p, 1 << 30):
                    best[p] = i + j
        if best:
            score[n] = best
    blocked: set[str] = set()
    max_level = max((s for b in score.values() for s in b.values()), default=-1)
    for level in range(max_level + 1):
        v2f: dict[str, set[str]] = {}
        f2v: dict[str, set[str]] = {}
        for n, best in score.items():
            if n in paths or n in ambiguous:
                continue
            for p, s in best.items():
                if s == level and p not in used and p not in blocked:
                    v2f.setdefault(n, set()).add(p)
                    f2v.setdefault(p, set()).add(n)
        done: set[str] = set()
        for n in v2f:
            if n in done:
                continue
            # the connected component of n
            comp_v, comp_f, todo = {n}, set(), [n]
            while todo:
                v = todo.pop()
                for p in v2f[v]:
                    if p not in comp_f:
                        comp_f.add(p)
                        for w in f2v[p]:
                            if w not in comp_v:
                                comp_v.add(w)
                                todo.append(w)
            done |= comp_v
            if len(comp_v) == 1 and len(comp_f) == 1:
                p = next(iter(comp_f))
                paths[n] = p
                used.add(p)
            else:
                for v in comp_v:
                    ambiguous[v] = sorted(v2f[v])
                blocked |= comp_f
    missing = [n for n in names if n not in paths]
    unused = [p for p in files if p not in used]
    return ImageMatch(paths={n: paths[n] for n in names if n in paths}, missing=missing,
                      unused=unused, ambiguous={n: ambiguous[n] for n in names
                                                if n in ambiguous},
                      image_dir=folder)


def match_radiometric(network, image_dir: str, exts=(".tif", ".tiff"), jpeg=None) -> ImageMatch:
    """The radiometric file of each view of ``network`` (a CameraNetwork, a list of Views or
    of image names) in ``image_dir``.

    Matching, in order: the view's relative path (``images/IR_0001.jpg`` ->
    ``image_dir/images/IR_0001.tif``); the base stem, case-insensitive (``DJI_0001_T.JPG`` ->
    ``dji_0001_t.TIF``); then the stem with the usual suffixes added or dropped (``_R``,
    ``-radiometric``, ``_radiometric``, ``_T``, ``_IR``...: ``22-18-41-880.jpg`` ->
    ``22-18-41-880-radiometric.tiff``), fewest suffixes first. Two views never share a file;
    a view with several candidates at the same level, or a file wanted by several views, is
    reported in ``ambiguous`` (and ``missing``/``unused``), not guessed. Only ``image_dir``
    itself is listed for ``unused`` (sub-folders such as CLAHE copies are not searched).

    ``jpeg``: a test of a JPEG file's content (radiometric or not, e.g.
    addon.radiometry.rjpeg's); then the views no TIFF matches are matched, by the same rules,
    to the radiometric JPEGs of the folder (a TIFF of the same image wins).
    """
    names = _view_names(network)
    first = _match(names, image_dir, _norm_exts(exts), RADIOMETRIC_SUFFIXES)
    if jpeg is None or not first.missing:
        return first
    rest = [n for n in first.missing if n not in first.ambiguous]
    second = _match(rest, image_dir, JPEG_EXTS, RADIOMETRIC_SUFFIXES, keep=jpeg)
    paths = {**first.paths, **second.paths}
    return ImageMatch(paths={n: paths[n] for n in names if n in paths},
                      missing=[n for n in names if n not in paths],
                      unused=first.unused + second.unused,
                      ambiguous={**first.ambiguous, **second.ambiguous},
                      image_dir=first.image_dir)


def match_masks(network, mask_dir: str, exts=MASK_EXTS) -> ImageMatch:
    """Per-image mask files (white = use) for the views of ``network`` in ``mask_dir``, by the
    same rules as :func:`match_radiometric`, also allowing ``_mask``/``-mask`` suffixes."""
    return _match(_view_names(network), mask_dir, _norm_exts(exts), MASK_SUFFIXES)
