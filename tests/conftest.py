"""Shared fixtures.

Engine tests import ``addon`` from the checkout and need no bpy. Integration tests use the
path a user takes: they build the extension zip with Blender's builder, install it into a
temporary ``BLENDER_USER_RESOURCES`` with ``bpy.ops.extensions.package_install_files`` and
drive it through ``bpy.ops``. ``BLENDER_USER_RESOURCES`` is set here, before anything imports
bpy, so no test touches a real user profile.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))

if "bpy" not in sys.modules:
    # Blender's user folder for this session (extensions installed by the tests go there,
    # ~600 MB with the wheels): removed at exit, so that test runs do not fill /tmp
    _USER = tempfile.mkdtemp(prefix="thermal3d-user-")
    os.environ["BLENDER_USER_RESOURCES"] = _USER
    import atexit
    import shutil

    atexit.register(shutil.rmtree, _USER, True)
SHARED = os.path.join(os.path.dirname(ROOT), "shared")


def blender_platform() -> str:
    m = platform.machine().lower()
    arch = "arm64" if m in ("arm64", "aarch64") else "x64"
    osname = {"linux": "linux", "win32": "windows", "darwin": "macos"}[sys.platform]
    return f"{osname}-{arch}"


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory):
    """The extension zip for this platform, built by scripts/build_extension.py (or the zip
    named by THERMAL3D_ZIP)."""
    given = os.environ.get("THERMAL3D_ZIP")
    if given:
        return given
    sys.path.insert(0, os.path.join(ROOT, "scripts"))
    import build_extension

    out = tmp_path_factory.mktemp("dist")
    (zip_path,) = build_extension.build([blender_platform()], out=str(out))
    return zip_path


@pytest.fixture(scope="session")
def ext(extension_zip):
    """The installed and enabled extension package (bl_ext.user_default.thermal3d)."""
    import importlib

    import bpy

    name = "bl_ext.user_default.thermal3d"
    if name not in bpy.context.preferences.addons:
        res = bpy.ops.extensions.package_install_files(
            filepath=extension_zip, repo="user_default", enable_on_install=True)
        assert res == {"FINISHED"}
    assert name in bpy.context.preferences.addons
    return importlib.import_module(name)


@pytest.fixture
def blank(ext):
    """An empty factory scene with the extension still enabled; yields bpy."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert "bl_ext.user_default.thermal3d" in bpy.context.preferences.addons
    yield bpy


def in_real_blender() -> bool:
    """True when the suite runs inside a Blender executable (tests/run_in_blender.py), not
    with the bpy wheel."""
    if "bpy" not in sys.modules:
        return False
    return bool(sys.modules["bpy"].app.binary_path)


def python_script_cmd(script: str, *args: str) -> list[str]:
    """Command line that runs a Python script the way users do in this environment: plain
    Python with the bpy wheel, or `blender -b --python SCRIPT -- ARGS` inside Blender."""
    if in_real_blender():
        import bpy

        return [bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1",
                "--python", script, "--", *args]
    return [sys.executable, script, *args]


def python_code_cmd(code: str) -> list[str]:
    """Command line that runs Python code with bpy available (see python_script_cmd)."""
    if in_real_blender():
        import bpy

        return [bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1",
                "--python-expr", code]
    return [sys.executable, "-c", code]
