"""Thermal 3D image converter: radiometric images -> °C TIFFs, and JPEGs to align.

    python scripts/thermal_images.py INPUT... --out DIR [--tiff] [--sfm] [--overwrite]
        [--units U | --scale S --offset O] [--dji-sdk DIR]
    blender -b --python scripts/thermal_images.py -- INPUT... --out DIR [...]

INPUT: radiometric images (TIFFs, FLIR R-JPEGs; DJI R-JPEGs with --dji-sdk) or folders (their
.tif/.tiff/.jpg/.jpeg files, not sub-folders, in name order). Every image the projection can
read becomes DIR/<stem>.tiff (--tiff, the default: float32 °C, NaN = unusable, units and
source in the GDAL metadata, the original EXIF) and/or DIR/sfm/<stem>.jpg (--sfm: 8-bit,
CLAHE-enhanced, the original EXIF, for COLMAP or Metashape to align;
addon/radiometry/convert.py). Nothing existing is replaced without --overwrite, and nothing is
written when any output exists. An image that cannot be read is reported by name (one line)
and the others are converted; the exit status is then 2. Needs no bpy.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import types
from importlib import import_module

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXIT_BAD_INPUT = 2
PROG = "thermal_images"


def _script_args() -> list[str]:
    """Arguments meant for this script, under `blender -b --python` or plain python."""
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1:]
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.binary_path and not getattr(bpy.app, "module", False):
        return []  # inside Blender without '--': Blender's own arguments only
    return sys.argv[1:]


def _ensure_dependencies() -> None:
    """tifffile and OpenCV importable: an installed extension's wheels, the interpreter's
    own, or (a checkout run by Blender) the checkout's .venv, appended after Blender's numpy."""
    if all(importlib.util.find_spec(m) is not None for m in ("tifffile", "cv2")):
        return
    venv = os.path.join(ROOT, ".venv", "lib", f"python{sys.version_info[0]}."
                        f"{sys.version_info[1]}", "site-packages")
    if os.path.isdir(venv):
        sys.path.append(venv)
    missing = [m for m in ("tifffile", "cv2") if importlib.util.find_spec(m) is None]
    if missing:
        raise SystemExit(f"{PROG}: error: {', '.join(missing)} not importable. Install the "
                         "Thermal 3D extension in this Blender, or run the README's setup "
                         "command so that .venv exists.")


def load_package():
    """The Thermal 3D package this script belongs to: the loaded one (an enabled extension)
    if its folder is this script's, else the checkout as a package whose __init__ (which
    imports bpy) is not run: the converter needs the engine only."""
    for name, mod in list(sys.modules.items()):
        f = getattr(mod, "__file__", None)
        if name.endswith("thermal3d") and f and os.path.dirname(os.path.abspath(f)) == ROOT:
            return mod
    name = "thermal3d" if "thermal3d" not in sys.modules else "thermal3d_checkout"
    mod = types.ModuleType(name)
    mod.__path__ = [ROOT]
    mod.__file__ = os.path.join(ROOT, "__init__.py")
    sys.modules[name] = mod
    return mod


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="thermal_images.py",
        description="Convert radiometric images to float32 °C TIFFs (DIR/<stem>.tiff) and/or "
                    "8-bit contrast-enhanced JPEGs for alignment (DIR/sfm/<stem>.jpg), "
                    "keeping their EXIF.")
    ap.add_argument("inputs", nargs="+", metavar="INPUT",
                    help="radiometric images or folders of them (.tif/.tiff/.jpg/.jpeg)")
    ap.add_argument("--out", required=True, metavar="DIR", help="output folder (made if missing)")
    ap.add_argument("--tiff", action="store_true",
                    help="DIR/<stem>.tiff: float32 °C (the default when neither is given)")
    ap.add_argument("--sfm", action="store_true",
                    help="DIR/sfm/<stem>.jpg: 8-bit CLAHE images with the EXIF, for COLMAP or "
                         "Metashape")
    ap.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    ap.add_argument("--units", choices=["celsius", "kelvin", "decikelvin", "centikelvin",
                                        "decicelsius", "tlinear"],
                    help="units of the raw values (default: detected)")
    ap.add_argument("--scale", type=float, help="degC = raw * scale + offset (with --offset)")
    ap.add_argument("--offset", type=float, help="see --scale")
    ap.add_argument("--dji-sdk", metavar="DIR",
                    help="folder of DJI's Thermal SDK, for DJI R-JPEGs")
    return ap


def log(msg: str) -> None:
    print(f"[thermal3d] {msg}", file=sys.stderr, flush=True)


def run(args) -> int:
    pkg = load_package()
    convert = import_module(f"{pkg.__name__}.addon.radiometry.convert")
    SurveyError = import_module(f"{pkg.__name__}.addon.errors").SurveyError
    try:
        result = convert.convert_many(
            args.inputs, args.out, tiff=args.tiff or not args.sfm, sfm=args.sfm,
            units=args.units, scale=args.scale, offset=args.offset, dji_sdk=args.dji_sdk,
            overwrite=args.overwrite, log=lambda line: None if line.startswith("failed:")
            else log(line))
    except SurveyError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as e:  # e.g. an output folder that cannot be written
        where = f"{e.filename}: " if e.filename else ""
        print(f"{PROG}: error: {where}{e.strerror or e}. Check the path and that you may "
              "write there.", file=sys.stderr)
        return EXIT_BAD_INPUT
    for e in result.failed:
        print(f"{PROG}: error: {e}", file=sys.stderr)
    print(f"{PROG}: {result.summary()}", flush=True)
    return EXIT_BAD_INPUT if result.failed else 0


def main(argv=None) -> int:
    args = parser().parse_args(_script_args() if argv is None else argv)
    _ensure_dependencies()
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
