"""Scene <-> engine for surveys: cameras, sparse points, mesh, background images.

Used by the import operators and by ``scripts/thermal_batch.py``. Each camera's full
calibration is kept in double precision on the camera data block as the ID property
``thermal3d`` (keys: model, params, width, height, R, t, image_name, image_id, camera_id),
where ``camera_from_blender`` reads it back; the Blender lens/shift/aspect are derived from it.
"""

from __future__ import annotations

import os

import bpy
import mathutils
import numpy as np

from ..addon.cameras.blender import blender_camera_settings, blender_matrix_world, clip_range
from ..addon.cameras.models import CameraModel
from ..addon.cameras.network import CameraNetwork, View
from ..addon.cameras.preview import camera_preview
from ..addon.errors import SurveyError
from ..addon.formats.mesh_files import check_mesh_file
from ..addon.images.files import find_image

PROP = "thermal3d"
SURVEY_PROP = "thermal3d_survey"


# --------------------------------------------------------------------------- cameras

def store_calibration(cam: bpy.types.Camera, view: View) -> None:
    """Keep the view's full calibration and pose on the camera data block."""
    c = view.camera
    cam[PROP] = {
        "model": c.model,
        "params": [float(p) for p in c.params],
        "width": int(c.width),
        "height": int(c.height),
        "R": [float(x) for x in np.asarray(view.R).ravel()],
        "t": [float(x) for x in np.asarray(view.t).ravel()],
        "image_name": view.name,
        "image_id": int(view.image_id) if view.image_id is not None else -1,
        "camera_id": int(view.camera_id) if view.camera_id is not None else -1,
    }


def camera_from_blender(obj: bpy.types.Object) -> View:
    """The engine's View of an imported camera object (exact, from the stored calibration)."""
    cam = obj.data
    if not isinstance(cam, bpy.types.Camera) or PROP not in cam:
        raise SurveyError(f"'{obj.name}' is not a camera imported by Thermal 3D.",
                          hint="Import the survey with File > Import > Thermal 3D.")
    d = cam[PROP]
    model = CameraModel(str(d["model"]), int(d["width"]), int(d["height"]),
                        np.array(d["params"], dtype=np.float64))
    R = np.array(d["R"], dtype=np.float64).reshape(3, 3)
    t = np.array(d["t"], dtype=np.float64)
    image_id = int(d.get("image_id", -1))
    return View(str(d["image_name"]), model, R, t, image_id=None if image_id < 0 else image_id)


def apply_camera_resolution(scene: bpy.types.Scene, obj: bpy.types.Object) -> bool:
    """Set the scene's render size and pixel aspect to the camera's own. False if not ours."""
    cam = obj.data if obj is not None else None
    if cam is None or not isinstance(cam, bpy.types.Camera) or PROP not in cam:
        return False
    d = cam[PROP]
    view = camera_from_blender(obj)
    s = blender_camera_settings(view.camera.fx, view.camera.fy, view.camera.cx, view.camera.cy,
                                int(d["width"]), int(d["height"]))
    r = scene.render
    if (r.resolution_x, r.resolution_y, r.resolution_percentage) != (s.resolution_x,
                                                                      s.resolution_y, 100):
        r.resolution_x, r.resolution_y, r.resolution_percentage = \
            s.resolution_x, s.resolution_y, 100
    if (abs(r.pixel_aspect_x - s.pixel_aspect_x) > 1e-9
            or abs(r.pixel_aspect_y - s.pixel_aspect_y) > 1e-9):
        r.pixel_aspect_x, r.pixel_aspect_y = s.pixel_aspect_x, s.pixel_aspect_y
    return True


def _setup_camera(cam: bpy.types.Camera, view: View, clip) -> None:
    c = view.camera
    s = blender_camera_settings(c.fx, c.fy, c.cx, c.cy, c.width, c.height)
    cam.sensor_fit = "AUTO"
    cam.sensor_width = s.sensor_width
    cam.lens = s.lens
    cam.shift_x = s.shift_x
    cam.shift_y = s.shift_y
    cam.clip_start, cam.clip_end = clip
    cam.display_size = 0.5
    store_calibration(cam, view)


# --------------------------------------------------------------------------- images

def _background_image(path: str, view: View) -> bpy.types.Image:
    """A packed 8-bit Blender image of the photo, resampled onto the camera's pinhole so that
    it lines up with the model (see addon.cameras.preview); radiometric rasters are
    contrast-stretched
    for display only."""
    img8 = camera_preview(path, view.camera)
    h, w = img8.shape[:2]
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[..., :3] = (img8[..., None] if img8.ndim == 2 else img8) / 255.0
    img = bpy.data.images.new(f"{view.key} preview", w, h, alpha=False, float_buffer=False)
    img.pixels.foreach_set(rgba[::-1].ravel())  # Blender rows start at the bottom
    img.pack()
    img.buffers_free()  # keep only the packed PNG in memory
    img["thermal3d_source"] = path
    return img


def _set_background(cam: bpy.types.Camera, image: bpy.types.Image) -> None:
    cam.show_background_images = True
    bg = cam.background_images.new()
    bg.image = image
    bg.alpha = 1.0
    bg.frame_method = "STRETCH"  # the camera frame is exactly the image, pixel aspect included
    bg.display_depth = "BACK"


# --------------------------------------------------------------------------- survey

def _point_cloud(name: str, xyz: np.ndarray, rgb: np.ndarray) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    n = len(xyz)
    mesh.vertices.add(n)
    mesh.vertices.foreach_set("co", np.ascontiguousarray(xyz, dtype=np.float32).ravel())
    if n:
        attr = mesh.color_attributes.new("Col", "BYTE_COLOR", "POINT")
        rgba = np.ones((n, 4), dtype=np.float32)
        rgba[:, :3] = rgb / 255.0
        attr.data.foreach_set("color_srgb", rgba.ravel())
    mesh.update()
    return bpy.data.objects.new(name, mesh)


def survey_name(source: str) -> str:
    """A readable survey name from its path: the project folder, not 'sparse' or '0'
    (workspace/sparse/0 -> workspace; bundle.out -> its folder)."""
    parts = [p for p in os.path.abspath(source or "survey").split(os.sep) if p]
    if parts and os.path.splitext(parts[-1])[1]:
        parts = parts[:-1]
    while len(parts) > 1 and (parts[-1].isdigit() or parts[-1].lower() in ("sparse", "bundler")):
        parts = parts[:-1]
    return parts[-1] if parts else "survey"


def build_survey(scene: bpy.types.Scene, network: CameraNetwork, name: str | None = None,
                 image_dir: str | None = None, with_points: bool = True,
                 set_resolution: bool = True) -> bpy.types.Collection:
    """Create the survey collection: one camera per view (named by View.key: the image stem), the
    sparse points as a vertex-only mesh, camera backgrounds from image_dir. All or nothing:
    on any error everything created is removed again and the error re-raised."""
    name = name or f"Survey {survey_name(network.source)}"
    created: list = []
    try:
        coll = bpy.data.collections.new(name)
        created.append(coll)
        coll[SURVEY_PROP] = {
            "source": network.source, "format": network.format,
            "image_dir": image_dir or "", "views": len(network.views),
            "skipped": {k: int(v) for k, v in network.skipped.items()},
        }
        depths = None
        if with_points and len(network.points):
            sample = network.points[:: max(1, len(network.points) // 2000)]
            depths = np.concatenate([v.to_camera(sample)[:, 2]
                                     for v in network.views[:: max(1, len(network.views) // 50)]])
        clip = clip_range(depths)
        cams_coll = bpy.data.collections.new(f"{name} cameras")
        created.append(cams_coll)
        coll.children.link(cams_coll)
        missing = 0
        for view in network.views:
            cam = bpy.data.cameras.new(view.key)
            created.append(cam)
            _setup_camera(cam, view, clip)
            obj = bpy.data.objects.new(view.key, cam)
            created.append(obj)
            obj.matrix_world = mathutils.Matrix(blender_matrix_world(view.R, view.t).tolist())
            cams_coll.objects.link(obj)
            if image_dir:
                path = find_image(image_dir, view.name)
                if path is None:
                    missing += 1
                else:
                    img = _background_image(path, view)
                    created.append(img)
                    _set_background(cam, img)
        if image_dir and missing:
            network.messages.append(f"{missing} of {len(network.views)} images were not found "
                                    f"in {image_dir}; their cameras have no background.")
        if with_points and len(network.points):
            pts = _point_cloud(f"{name} points", network.points, network.colors)
            created += [pts, pts.data]
            coll.objects.link(pts)
        scene.collection.children.link(coll)
    except BaseException:
        for block in reversed(created):
            _remove(block)
        raise
    size = network.common_size()
    aspects = {round(v.camera.fx / v.camera.fy, 12) for v in network.views}
    first = next(iter(cams_coll.objects), None)
    if set_resolution and size is not None and len(aspects) == 1 and first is not None:
        apply_camera_resolution(scene, first)
        if scene.camera is None:
            scene.camera = first
    elif set_resolution:
        network.messages.append("The cameras differ in image size or pixel aspect: use "
                                "'Set Scene to Camera' before looking through one.")
    return coll


def _remove(block) -> None:
    try:
        if isinstance(block, bpy.types.Object):
            bpy.data.objects.remove(block)
        elif isinstance(block, bpy.types.Camera):
            bpy.data.cameras.remove(block)
        elif isinstance(block, bpy.types.Mesh):
            bpy.data.meshes.remove(block)
        elif isinstance(block, bpy.types.Image):
            if block.users == 0:
                bpy.data.images.remove(block)
        elif isinstance(block, bpy.types.Collection):
            bpy.data.collections.remove(block)
    except ReferenceError:
        pass


def remove_objects(objs) -> None:
    """Remove objects (and their now unused data) created by a failed import."""
    for o in objs:
        data = o.data
        bpy.data.objects.remove(o)
        if data is not None and data.users == 0:
            _remove(data)


def survey_cameras(coll: bpy.types.Collection) -> list[bpy.types.Object]:
    """Thermal 3D camera objects in a survey collection (recursively), in name order."""
    return sorted((o for o in coll.all_objects if o.type == "CAMERA" and PROP in o.data),
                  key=lambda o: o.name)


def network_from_scene(coll: bpy.types.Collection) -> CameraNetwork:
    """Rebuild the engine's CameraNetwork from a survey collection."""
    views = [camera_from_blender(o) for o in survey_cameras(coll)]
    meta = coll.get(SURVEY_PROP, {})
    return CameraNetwork(views, source=str(meta.get("source", "")),
                         format=str(meta.get("format", "")))


# --------------------------------------------------------------------------- mesh

MESH_EXTS = (".ply", ".obj", ".glb", ".gltf")


def import_mesh(path: str, gltf_axes: str = "SPEC") -> list[bpy.types.Object]:
    """Import a mesh with Blender's own importer so that it lands in the cameras' frame.

    PLY and OBJ store coordinates in the survey frame: they are read without axis conversion
    (Blender's OBJ importer would otherwise turn Y-up into Z-up). glTF is +Y up by
    specification and Blender converts it to +Z up, which restores the frame of any mesh that
    was exported from the survey frame by a spec-following tool (gltf_axes='SPEC');
    gltf_axes='AS_STORED' takes the stored numbers as survey coordinates instead.
    Returns the new objects.
    """
    if not os.path.isfile(path):
        raise SurveyError("the mesh file does not exist.", path,
                          hint="Check the path, or export the mesh from the reconstruction "
                               "software as PLY, OBJ or glTF.")
    ext = os.path.splitext(path)[1].lower()
    if ext not in MESH_EXTS:
        raise SurveyError(f"'{ext}' meshes are not supported.", path,
                          hint="Use PLY, OBJ, glTF or GLB.")
    check_mesh_file(path)       # what Blender's importers would silently change
    before = set(bpy.data.objects)
    try:
        if ext == ".ply":
            bpy.ops.wm.ply_import(filepath=path, forward_axis="Y", up_axis="Z")
        elif ext == ".obj":
            bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")
        else:
            if not hasattr(bpy.ops.import_scene, "gltf"):
                import addon_utils
                addon_utils.enable("io_scene_gltf2", default_set=True)
            bpy.ops.import_scene.gltf(filepath=path)
    except RuntimeError as e:
        raise SurveyError(f"Blender could not import the mesh: {str(e).strip()}", path,
                          hint="Check that the file is a complete, valid mesh.") from None
    new = [o for o in bpy.data.objects if o not in before]
    meshes = [o for o in new if o.type == "MESH"]
    if not meshes or not any(len(o.data.polygons) for o in meshes):
        remove_objects(new)
        raise SurveyError("the file holds no mesh faces.", path,
                          hint="Export the reconstructed surface (not only points).")
    if ext in (".glb", ".gltf") and gltf_axes == "AS_STORED":
        undo = mathutils.Matrix.Rotation(-np.pi / 2, 4, "X")
        for o in new:
            if o.parent is None:
                o.matrix_world = undo @ o.matrix_world
    return new


def add_markers(coll, markers: dict, residuals: dict) -> list:
    """Empties for markers with a 3-D position, named '<label> <rms> px', holding their
    reprojection residuals; the overall RMS goes on the survey collection."""
    sub = bpy.data.collections.new(f"{coll.name} markers")
    coll.children.link(sub)
    out = []
    for label, m in markers.items():
        X = m.get("reference")
        r = residuals["markers"].get(label)
        if X is None:
            continue
        name = f"{label} {r['rms_px']:.2f} px" if r else f"{label} (not measured)"
        e = bpy.data.objects.new(name, None)
        e.empty_display_type = "PLAIN_AXES"
        e.empty_display_size = 0.2
        e.location = tuple(float(v) for v in X)
        e.show_name = True
        e["thermal3d_marker"] = {"label": label, "rms_px": float(r["rms_px"]) if r else -1.0,
                                 "count": int(r["count"]) if r else 0}
        sub.objects.link(e)
        out.append(e)
    meta = coll[SURVEY_PROP]
    meta["markers_rms_px"] = float(residuals["rms_px"])
    meta["markers_count"] = int(residuals["count"])
    return out
