"""Lossless OpenEXR input/output for thermal textures (OpenEXR 3.x Python bindings).

Thermal textures keep measured temperatures, so a round trip must be bit-exact:

* every channel is a float32 ``(H, W)`` array written as 32-bit FLOAT pixels (never HALF);
* only lossless compressions are accepted (``zip`` default, ``zips``, ``piz``, ``rle``,
  ``none``); lossy ones (``pxr24`` rounds float32 to 24 bits, ``b44``/``dwa`` quantise) are
  refused;
* rows are top-down: row 0 of the array is the top scanline of the image (EXR ``y`` grows
  downwards from ``dataWindow.min.y``), stored in ``INCREASING_Y`` line order. That is how
  glTF and Blender address image files, so no flip is needed anywhere.

Measured with OpenEXR 3.5.3: every float32 bit pattern survives all accepted compressions,
NaN payloads and signs included (quiet and signalling NaNs are not canonicalised), as do
-0.0, +-inf and denormals.

Header attributes: ``str`` is written as a string attribute (UTF-8; several KB of JSON is
fine), ``float`` as a 64-bit *double* attribute (the bindings would otherwise write a 32-bit
float and round it), ``int`` as a 32-bit int attribute (values outside int32 are refused: the
bindings would silently wrap them). ``read_exr`` returns them with the same Python types.

This module never imports bpy.
"""

from __future__ import annotations

import contextlib
import io
import os
import uuid
from fractions import Fraction

import numpy as np

from ..errors import SurveyError
from ..outputs import check_new

try:  # the engine must import without OpenEXR; the error comes when EXR is used
    import OpenEXR
except ImportError:  # pragma: no cover - exercised only without the wheel
    OpenEXR = None

__all__ = ["write_exr", "read_exr", "read_exr_header", "LOSSLESS_COMPRESSIONS",
           "LOSSY_COMPRESSIONS"]

#: Accepted compression names -> OpenEXR attribute names (all lossless for FLOAT pixels).
LOSSLESS_COMPRESSIONS = {
    "zip": "ZIP_COMPRESSION",
    "zips": "ZIPS_COMPRESSION",
    "piz": "PIZ_COMPRESSION",
    "rle": "RLE_COMPRESSION",
    "none": "NO_COMPRESSION",
}

#: Names refused because they can change pixel values.
LOSSY_COMPRESSIONS = ("pxr24", "b44", "b44a", "dwaa", "dwab")

# Header attributes OpenEXR manages itself; a caller attribute must not replace them.
_RESERVED = frozenset({
    "channels", "compression", "dataWindow", "displayWindow", "lineOrder",
    "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "type", "tiles",
    "name", "version", "chunkCount", "maxSamplesPerPixel",
})

_INT32_MIN, _INT32_MAX = -(2 ** 31), 2 ** 31 - 1
_EXR_MAGIC = b"\x76\x2f\x31\x01"


def _require_openexr():
    if OpenEXR is None:
        raise SurveyError("The OpenEXR Python module is not installed.",
                          hint="Install the extension with its bundled wheels "
                               "(or `pip install OpenEXR` for development).")
    return OpenEXR


@contextlib.contextmanager
def _threads(exr):
    """OpenEXR's global thread pool sized to this machine's cores plus one while a file is
    written or read, then restored. The pool is empty by default (0 threads), so the
    bindings compress and decompress on the calling thread: a 4096² file of 9 channels took
    4.5 s to write with ZIP here, 2.3 s with 2 threads and 2.1 s with 3 (the calling thread
    mostly feeds and waits). The bytes written do not depend on the count."""
    get = getattr(exr, "global_thread_count", None)
    put = getattr(exr, "set_global_thread_count", None)
    if get is None or put is None:          # older bindings: nothing to size
        yield
        return
    old = int(get())
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):        # not Linux
        n = os.cpu_count() or 1
    put(max(n + 1, old))
    try:
        yield
    finally:
        put(old)


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------

def _compression(name: str):
    if not isinstance(name, str):
        raise ValueError(f"compression must be a name such as 'zip', not {name!r}")
    key = name.strip().lower()
    allowed = ", ".join(LOSSLESS_COMPRESSIONS)
    if key in LOSSY_COMPRESSIONS:
        raise ValueError(
            f"compression {name!r} is lossy: it changes values (e.g. pxr24 rounds float32 "
            f"to 24 bits, b44/dwa quantise), which must not happen to measured "
            f"temperatures. Use one of: {allowed}.")
    if key not in LOSSLESS_COMPRESSIONS:
        raise ValueError(f"unknown compression {name!r}; use one of: {allowed}.")
    return getattr(_require_openexr(), LOSSLESS_COMPRESSIONS[key])


def _check_channels(channels) -> dict[str, np.ndarray]:
    if not isinstance(channels, dict) or not channels:
        raise ValueError("channels must be a non-empty dict of name -> float32 (H, W) array")
    out: dict[str, np.ndarray] = {}
    shape = None
    first = None
    for name, arr in channels.items():
        if not isinstance(name, str) or not name or len(name.encode("utf-8")) > 255:
            raise ValueError(f"channel name {name!r} must be a non-empty string of at most "
                             f"255 bytes")
        if not isinstance(arr, np.ndarray):
            raise ValueError(f"channel {name!r} must be a numpy array, not "
                             f"{type(arr).__name__}")
        if arr.dtype.kind != "f" or arr.dtype.itemsize != 4:
            extra = (" Round it to float32 yourself (arr.astype(np.float32)) if that "
                     "precision is acceptable." if arr.dtype.kind == "f" else "")
            raise ValueError(f"channel {name!r} has dtype {arr.dtype}; only float32 is "
                             f"written (as 32-bit FLOAT pixels).{extra}")
        if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ValueError(f"channel {name!r} has shape {arr.shape}; expected a non-empty "
                             f"(H, W) array")
        if shape is None:
            shape, first = arr.shape, name
        elif arr.shape != shape:
            raise ValueError(f"channel {name!r} has shape {arr.shape} but channel {first!r} "
                             f"has {shape}; all channels must have the same shape")
        # native byte order, C order; a bit-preserving copy only when needed
        out[name] = np.ascontiguousarray(arr, dtype=np.float32)
    return out


def _check_attributes(attributes) -> dict[str, object]:
    if attributes is None:
        return {}
    if not isinstance(attributes, dict):
        raise ValueError("attributes must be a dict of name -> str | float | int")
    out: dict[str, object] = {}
    for name, value in attributes.items():
        if not isinstance(name, str) or not name or len(name.encode("utf-8")) > 255:
            raise ValueError(f"attribute name {name!r} must be a non-empty string of at "
                             f"most 255 bytes")
        if name in _RESERVED:
            raise ValueError(f"attribute {name!r} is a standard OpenEXR attribute set by "
                             f"write_exr; choose another name")
        if isinstance(value, (bool, np.bool_)):
            raise ValueError(f"attribute {name!r} is a bool; pass an int (0/1) or a string")
        if isinstance(value, str):
            out[name] = value
        elif isinstance(value, (int, np.integer)):
            v = int(value)
            if not _INT32_MIN <= v <= _INT32_MAX:
                raise ValueError(f"attribute {name!r} = {v} does not fit a 32-bit EXR int "
                                 f"attribute; pass it as a string or float")
            out[name] = v
        elif isinstance(value, (float, np.floating)):
            # a 1-element float64 array is how the bindings spell a double attribute
            out[name] = np.array([float(value)], dtype=np.float64)
        else:
            raise ValueError(f"attribute {name!r} has type {type(value).__name__}; "
                             f"only str, float and int are written")
    return out


def write_exr(path: str, channels: dict[str, np.ndarray],
              attributes: dict[str, str | float | int] | None = None,
              compression: str = "zip", overwrite: bool = False) -> str:
    """Write a single-part scanline EXR with 32-bit FLOAT channels, atomically.

    ``channels`` maps names (``"T"``, ``"n"``, ``"std"`` ...) to float32 ``(H, W)`` arrays,
    row 0 = top row of the image. The file is written to a temporary file in the same
    folder and moved into place, so readers never see a half-written file and a failed
    write leaves any existing file untouched. Returns the path written.

    Raises ``ValueError`` for bad input (dtype, shape, compression, attribute types) and
    :class:`SurveyError` when the file exists (and ``overwrite`` is false) or cannot be
    written.
    """
    exr = _require_openexr()
    path = os.fspath(path)
    comp = _compression(compression)
    chans = _check_channels(channels)
    attrs = _check_attributes(attributes)

    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise SurveyError(f"Cannot write {os.path.basename(path)}: the folder does not "
                          f"exist.", folder, hint="Create the folder or choose another "
                                                  "output path.")
    if os.path.isdir(path):
        raise SurveyError("Cannot write the EXR file: a folder has this name.", path,
                          hint="Choose a file name.")
    check_new(path, overwrite, "the output file", folder=False)

    header = dict(attrs)
    header["compression"] = comp
    header["type"] = exr.scanlineimage
    header["lineOrder"] = exr.INCREASING_Y

    tmp = os.path.join(folder, f".{os.path.basename(path)}.{uuid.uuid4().hex[:12]}.tmp")
    try:  # create the temporary file ourselves: a clear error for an unwritable folder
        os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
    except OSError as err:
        raise SurveyError(f"Cannot write into this folder ({err.strerror or err}).", folder,
                          hint="Choose a writable output folder.") from err
    try:
        try:
            with _threads(exr):
                exr.File(header, chans).write(tmp)
        except Exception as err:  # OpenEXR raises RuntimeError with its own wording
            raise SurveyError(f"Cannot write the EXR file: {err}", path,
                              hint="Check the free disk space and the output folder.") \
                from err
        if overwrite:
            os.replace(tmp, path)
        else:
            _move_no_clobber(tmp, path)
    except OSError as err:
        raise SurveyError(f"Cannot write the EXR file: {err.strerror or err}", path,
                          hint="Check the output folder's permissions.") from err
    finally:
        with contextlib.suppress(OSError):
            if os.path.lexists(tmp):
                os.remove(tmp)
    return path


def _move_no_clobber(tmp: str, path: str) -> None:
    """Move ``tmp`` to ``path`` unless ``path`` appeared meanwhile (then SurveyError)."""
    try:
        os.link(tmp, path)  # atomic, fails if path exists
    except FileExistsError:
        raise SurveyError("The output file already exists; nothing was written.", path,
                          hint="Pass --overwrite to replace it, or choose another name.") \
            from None
    except OSError:  # no hard links here (FAT, some network shares)
        if os.path.lexists(path):
            raise SurveyError("The output file already exists; nothing was written.",
                              path, hint="Pass --overwrite to replace it, or choose "
                                         "another name.") from None
        os.replace(tmp, path)
    else:
        os.remove(tmp)


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------

def _py_value(value):
    """Header value -> plain Python (enums -> short names, arrays -> tuples)."""
    exr = OpenEXR
    if isinstance(value, exr.Compression):
        name = value.name
        return "none" if name == "NO_COMPRESSION" else name.replace("_COMPRESSION", "").lower()
    if isinstance(value, (exr.LineOrder, exr.Storage, exr.Envmap)):
        return value.name.lower()
    if isinstance(value, np.ndarray):
        if value.dtype == np.float64 and value.shape == (1,):
            return float(value[0])  # a double attribute
        return _to_tuple(value.tolist())
    if isinstance(value, tuple):
        return tuple(_py_value(v) for v in value)
    if isinstance(value, list):
        return [v.name if isinstance(v, exr.Channel) else _py_value(v) for v in value]
    if isinstance(value, (str, int, float, Fraction)):
        return value
    return value  # timecode, keycode, preview image ...: kept as the bindings give them


def _to_tuple(x):
    return tuple(_to_tuple(v) for v in x) if isinstance(x, list) else x


def read_exr(path: str) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """Read an EXR file: ``(channels, attributes)``.

    ``channels`` maps channel names to float32 ``(H, W)`` arrays of the data window, row 0 =
    top row (whatever the file's line order). HALF channels are widened to float32
    exactly; UINT and subsampled channels are refused. ``attributes`` holds every header
    attribute, Python-typed (custom ones as str / float / int, ``compression`` as e.g.
    ``"zip"``, ``dataWindow`` as ``((xmin, ymin), (xmax, ymax))``, ``channels`` as a list of
    names).
    """
    exr = _require_openexr()
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise SurveyError("EXR file not found.", path,
                          hint="Check the path (or write the texture first).")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as err:
        raise SurveyError(f"Cannot read the EXR file: {err.strerror or err}", path) from err
    if magic != _EXR_MAGIC:
        raise SurveyError("Not an OpenEXR file (wrong signature).", path,
                          hint="Choose a .exr texture written by Thermal 3D.")

    captured = io.StringIO()  # the bindings print (not raise) pixel-read failures
    try:
        with contextlib.redirect_stdout(captured), _threads(exr):
            f = exr.File(path, separate_channels=True)
        parts = f.parts
    except Exception as err:
        raise SurveyError(f"Cannot read the EXR file, it is corrupt or truncated: {err}",
                          path, hint="Write the texture again.") from err
    if not parts:
        detail = captured.getvalue().strip()
        raise SurveyError("Cannot read the EXR pixels, the file is corrupt or truncated"
                          + (f" ({detail})" if detail else "") + ".", path,
                          hint="Write the texture again.")
    if len(parts) > 1:
        raise SurveyError(f"The EXR file has {len(parts)} parts; only single-part files are "
                          f"read.", path, hint="Save it as a single-part EXR.")
    part = parts[0]
    raw_header = part.header
    if raw_header.get("type") not in (exr.scanlineimage, exr.tiledimage):
        raise SurveyError("Deep EXR files are not supported.", path,
                          hint="Save a flat (scanline) EXR.")
    (xmin, ymin), (xmax, ymax) = (tuple(int(v) for v in b) for b in raw_header["dataWindow"])
    shape = (ymax - ymin + 1, xmax - xmin + 1)

    channels: dict[str, np.ndarray] = {}
    for name, ch in part.channels.items():
        if ch.xSampling != 1 or ch.ySampling != 1:
            raise SurveyError(f"Channel {name!r} is subsampled; not supported.", path)
        px = ch.pixels
        if px is None or px.ndim != 2 or px.shape != shape:
            raise SurveyError(f"Channel {name!r} has no readable (H, W) pixels.", path,
                              hint="Write the texture again.")
        if px.dtype == np.float16:
            px = px.astype(np.float32)  # exact
        elif px.dtype != np.float32:
            raise SurveyError(f"Channel {name!r} holds {px.dtype} pixels; thermal textures "
                              f"store float.", path)
        channels[name] = px

    attributes = {k: _py_value(v) for k, v in raw_header.items()}
    return channels, attributes


def read_exr_header(path: str) -> dict[str, object]:
    """The header attributes of an EXR file (as read_exr gives them: ``channels`` a list of
    names), without reading its pixels; SurveyError when it is not a readable EXR."""
    exr = _require_openexr()
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            if fh.read(4) != _EXR_MAGIC:
                raise SurveyError("Not an OpenEXR file (wrong signature).", path)
        with contextlib.redirect_stdout(io.StringIO()):
            f = exr.File(path, header_only=True)
        header = f.header()
    except SurveyError:
        raise
    except Exception as err:
        raise SurveyError(f"Cannot read the EXR header: {err}", path) from err
    return {k: _py_value(v) for k, v in header.items()}
