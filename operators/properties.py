"""The scene's Thermal 3D settings (PropertyGroups, saved with the .blend): the display
(palette, range, isotherm bands, building-audit alarms, colour bar), the regions of interest
with their statistics, and the radiometric correction (emissivities, reflected temperature,
atmosphere). Scene.thermal3d_display, .thermal3d_regions (+ _index), .thermal3d_radiometry;
a survey camera's thermogram and its measurements, Object.thermal3d_thermogram.

Temperatures are stored in °C (the .blend files and all the code read them so). Each absolute
temperature X also has a companion X_K (for a name ending in _C: reflected_C → reflected_K)
with unit='TEMPERATURE': its value is in kelvin, Blender shows it in the scene's temperature
unit, and setting it sets the °C property (whose update then runs). The panels draw the
companion where the scene has a unit system (temperature_prop). Temperature differences (a
standard deviation) are in K = °C and have no companion: Blender would add 273.15 to them.
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..addon.display.palettes import PALETTES
from ..addon.inspection.alarms import MOULD_MARGIN_K
from ..addon.radiometry.materials import PRESETS
from .display_scene import apply_display

#: 0 °C in kelvin
ZERO_CELSIUS_K = 273.15
#: what a companion's description adds to the °C property's
UNIT_NOTE = " (shown in the scene's temperature unit)"


def kelvin_name(celsius: str) -> str:
    """The name of the kelvin companion of a °C property: range_min → range_min_K,
    reflected_C → reflected_K."""
    return (celsius[:-2] if celsius.endswith("_C") else celsius) + "_K"


def kelvin_companion(celsius: str, name: str, description: str, *, min=None, max=None,
                     soft_min=None, soft_max=None, precision: int = 2):
    """A FloatProperty(unit='TEMPERATURE') in kelvin that reads and writes the °C property
    `celsius` of the same struct (PropertyGroup or operator). `name`, `description` and the
    limits (in °C) are the °C property's: "°C" leaves the name and the description, the
    limits gain 273.15 and the description says it is shown in the scene's unit. Setting it
    assigns the °C property, so that property's update runs as if it were set itself."""

    def get(self):
        return getattr(self, celsius) + ZERO_CELSIUS_K

    def set(self, value):
        setattr(self, celsius, value - ZERO_CELSIUS_K)

    limits = {k: v + ZERO_CELSIUS_K for k, v in (("min", min), ("max", max),
                                                ("soft_min", soft_min), ("soft_max", soft_max))
              if v is not None}
    return FloatProperty(name=name.replace(" (°C)", "").replace(" °C", ""),
                         description=description.replace(" (°C)", "") + UNIT_NOTE,
                         unit="TEMPERATURE", precision=precision, get=get, set=set, **limits)


def temperature_prop(scene, data, prop: str) -> str:
    """The property of `data` to draw for `prop`: its kelvin companion (shown in the scene's
    temperature unit) when the scene has a unit system and `data` has one, else `prop` with
    its °C label (without units Blender would show the companion's raw kelvin; also for a
    property that is no temperature, so any property may be passed)."""
    if scene.unit_settings.system != "NONE":
        companion = kelvin_name(prop)
        if hasattr(data, companion):
            return companion
    return prop


def prop_temperature(layout, context, data, prop: str, **kw) -> None:
    """layout.prop() of `prop`, or of its companion (temperature_prop): for the panels and
    the operators' own draw()."""
    layout.prop(data, temperature_prop(context.scene, data, prop), **kw)


def prefer_celsius(scene) -> bool:
    """Show the scene's temperatures in °C: the first time Thermal 3D sets up a scene
    (scene["thermal3d_units"] not yet set), a metric scene showing kelvin (Blender's default)
    or the adaptive unit (also kelvin) is switched to Celsius. True when it changed the unit.
    Once set up, the scene's unit is the user's: a later choice of kelvin stays, and so does
    the imperial system (°F)."""
    if scene.get("thermal3d_units"):
        return False
    scene["thermal3d_units"] = True
    units = scene.unit_settings
    if units.system == "METRIC" and units.temperature_unit in ("ADAPTIVE", "KELVIN"):
        units.temperature_unit = "CELSIUS"
        return True
    return False


def _palette_items(self, context):
    return [(name, name.replace("-", " ").title(), f"{name} palette") for name in PALETTES]


def _update(self, context):
    apply_display(self)


def _update_item(self, context):
    """An isotherm band or alarm changed: the display settings of its scene are applied."""
    apply_display(self.id_data.thermal3d_display)


_BAND_KINDS = [("BETWEEN", "Between", "From ≤ T ≤ To"), ("ABOVE", "Above", "T ≥ From"),
               ("BELOW", "Below", "T ≤ To")]


class Thermal3DIsothermBand(bpy.types.PropertyGroup):
    """One isotherm band of the Display settings (drawn in the list's order: a later band
    over an earlier one)."""

    name: StringProperty(name="Name", default="Band", update=_update_item,
                         description="Name of the band (its areas are reported under it)")
    enabled: BoolProperty(name="Show", default=True, update=_update_item,
                          description="Show this band on the model")
    kind: EnumProperty(name="Kind", items=_BAND_KINDS, default="BETWEEN", update=_update_item,
                       description="Temperatures between two limits, above one or below one")
    low: FloatProperty(name="From °C", default=15.0, update=_update_item, precision=2,
                       description="Lower limit of the band, inclusive (°C)")
    high: FloatProperty(name="To °C", default=20.0, update=_update_item, precision=2,
                        description="Upper limit of the band, inclusive (°C)")
    low_K: kelvin_companion("low", "From °C", "Lower limit of the band, inclusive (°C)")
    high_K: kelvin_companion("high", "To °C", "Upper limit of the band, inclusive (°C)")
    color: FloatVectorProperty(name="Colour", subtype="COLOR_GAMMA", size=3, min=0, max=1,
                               default=(0.0, 1.0, 1.0), update=_update_item,
                               description="Colour of the band's temperatures")
    area_m2: FloatProperty(name="Area (m²)", default=float("nan"),
                           description="Surface area in the band (m²), from Compute Alarm "
                                       "Areas")
    share: FloatProperty(name="Share", default=float("nan"),
                         description="Share of the textured surface with a temperature that "
                                     "is in the band, from Compute Alarm Areas")
    computed_for: StringProperty(description="The definition the area was computed for")


def _margin_preset(self, context):
    if self.margin_preset == "CONDENSATION":
        self.margin = 0.0
    elif self.margin_preset == "MOULD":
        self.margin = MOULD_MARGIN_K


class Thermal3DAlarm(bpy.types.PropertyGroup):
    """One building-audit alarm of the Display settings: dew point (surfaces at or below the
    air's dew point plus a margin) or f_Rsi (temperature factor below a threshold); drawn
    over the isotherm bands, a later alarm over an earlier one."""

    name: StringProperty(name="Name", default="Alarm", update=_update_item,
                         description="Name of the alarm (its areas are reported under it)")
    enabled: BoolProperty(name="Show", default=True, update=_update_item,
                          description="Show this alarm on the model")
    kind: EnumProperty(name="Kind", default="DEWPOINT", update=_update_item, items=[
        ("DEWPOINT", "Dew Point", "Surfaces at or below the dew point of the room air plus a "
                                  "margin (condensation, or mould risk with about 3 K)"),
        ("FRSI", "f_Rsi", "Surfaces whose temperature factor (T − T_out) / (T_in − T_out) is "
                          "below a threshold (insulation, thermal bridges)")],
                       description="What the alarm marks")
    air_C: FloatProperty(name="Air T (°C)", default=20.0, min=-45.0, max=60.0,
                         update=_update_item,
                         description="Temperature of the room air at the surfaces (°C)")
    air_K: kelvin_companion("air_C", "Air T (°C)",
                            "Temperature of the room air at the surfaces (°C)",
                            min=-45.0, max=60.0)
    humidity: FloatProperty(name="Humidity (%)", default=50.0, min=0.1, max=100.0,
                            update=_update_item,
                            description="Relative humidity of the room air (%)")
    margin_preset: EnumProperty(name="Criterion", default="CONDENSATION",
                                update=_margin_preset, items=[
                                    ("CONDENSATION", "Condensation (0 K)",
                                     "Surfaces at or below the dew point"),
                                    ("MOULD", "Mould Risk (+3 K)",
                                     "Surfaces within 3 K of the dew point: about 80 % "
                                     "surface humidity, where mould can grow"),
                                    ("CUSTOM", "Custom", "Type the margin")],
                                description="Condensation (margin 0 K) or mould risk "
                                            "(margin 3 K, about 80 % surface humidity)")
    margin: FloatProperty(name="Margin (K)", default=0.0, min=0.0, max=50.0,
                          update=_update_item,
                          description="Surfaces up to this much above the dew point are marked "
                                      "(K, a difference)")
    inside_C: FloatProperty(name="Inside T (°C)", default=20.0, update=_update_item,
                            description="Inside air temperature (°C)")
    inside_K: kelvin_companion("inside_C", "Inside T (°C)", "Inside air temperature (°C)")
    outside_C: FloatProperty(name="Outside T (°C)", default=-5.0, update=_update_item,
                             description="Outside air temperature (°C)")
    outside_K: kelvin_companion("outside_C", "Outside T (°C)", "Outside air temperature (°C)")
    threshold: FloatProperty(name="Threshold", default=0.7, min=0.01, max=1.0, precision=2,
                             update=_update_item,
                             description="Surfaces with f_Rsi below this are marked (0.7: DIN "
                                         "4108-2's minimum for thermal bridges)")
    color: FloatVectorProperty(name="Colour", subtype="COLOR_GAMMA", size=3, min=0, max=1,
                               default=(0.0, 0.5, 1.0), update=_update_item,
                               description="Colour of the marked surfaces")
    area_m2: FloatProperty(name="Area (m²)", default=float("nan"),
                           description="Surface area marked by the alarm (m²), from Compute "
                                       "Alarm Areas")
    share: FloatProperty(name="Share", default=float("nan"),
                         description="Share of the textured surface with a temperature that "
                                     "the alarm marks, from Compute Alarm Areas")
    computed_for: StringProperty(description="The definition the area was computed for")


class Thermal3DDisplaySettings(bpy.types.PropertyGroup):
    palette: EnumProperty(name="Palette", items=_palette_items, update=_update,
                          description="Colour palette of the temperature display")
    reverse: BoolProperty(name="Reverse", default=False, update=_update,
                          description="Run the palette from hot to cold")
    range_min: FloatProperty(name="Min", default=0.0, update=_update, precision=2,
                             description="Temperature (°C) at the bottom of the palette")
    range_max: FloatProperty(name="Max", default=30.0, update=_update, precision=2,
                             description="Temperature (°C) at the top of the palette")
    range_min_K: kelvin_companion("range_min", "Min",
                                  "Temperature (°C) at the bottom of the palette")
    range_max_K: kelvin_companion("range_max", "Max", "Temperature (°C) at the top of the palette")
    use_below: BoolProperty(name="Below Colour", default=False, update=_update,
                            description="Show temperatures below Min in their own colour")
    below_color: FloatVectorProperty(name="Below", subtype="COLOR_GAMMA", size=3, min=0,
                                     max=1, default=(0.0, 0.0, 0.0), update=_update,
                                     description="Colour of temperatures below the range")
    use_above: BoolProperty(name="Above Colour", default=False, update=_update,
                            description="Show temperatures above Max in their own colour")
    above_color: FloatVectorProperty(name="Above", subtype="COLOR_GAMMA", size=3, min=0,
                                     max=1, default=(1.0, 1.0, 1.0), update=_update,
                                     description="Colour of temperatures above the range")
    # (earlier versions' single isotherm, use_isotherm / isotherm_min / isotherm_max /
    # isotherm_color, becomes the first band when a .blend is loaded: display_scene)
    use_isotherms: BoolProperty(name="Isotherms", default=False, update=_update,
                                description="Highlight the temperatures of the isotherm bands")
    isotherms: CollectionProperty(type=Thermal3DIsothermBand,
                                  description="Isotherm bands, a later one drawn over an "
                                              "earlier one")
    isotherms_index: IntProperty(description="The active isotherm band")
    isotherm_rest: EnumProperty(name="Rest", default="GREY", update=_update,
                                items=[("GREY", "Grey", "Everything else in grey"),
                                       ("PALETTE", "Palette", "Everything else in the palette")],
                                description="How the temperatures outside the bands are shown")
    alarms: CollectionProperty(type=Thermal3DAlarm,
                               description="Building-audit alarms (dew point, f_Rsi), drawn "
                                           "over the isotherm bands")
    alarms_index: IntProperty(description="The active alarm")
    areas_seen_m2: FloatProperty(name="Textured Area (m²)", default=float("nan"),
                                 description="Surface with a temperature that the shares of "
                                             "Compute Alarm Areas are of (m²)")
    show_colorbar: BoolProperty(name="Colour Bar", default=True,
                                description="Show the colour bar in the 3D viewport")
    colorbar_position: EnumProperty(name="Position", default="right",
                                    items=[(p, p.title(), f"Colour bar at the {p}")
                                           for p in ("right", "left", "top", "bottom")],
                                    description="Where the colour bar sits in the viewport")
    lock: BoolProperty(name="Lock Range", default=False,
                       description="Keep this range when new textures are projected, so that "
                                   "surveys can be compared")


class Thermal3DRegion(bpy.types.PropertyGroup):
    name: StringProperty(name="Name",
                         description="Name of the region")
    source: StringProperty(name="Source", description="How the region was chosen")
    faces_json: StringProperty(description="Face indices of the thermal object (JSON)")
    stats_json: StringProperty(description="Statistics (JSON, as exported)")
    area_m2: FloatProperty(name="Area (m²)",
                           description="Surface area of the region (m²)")
    mean: FloatProperty(name="Mean (°C)",
                        description="Area-weighted mean temperature of the region (°C)")
    median: FloatProperty(name="Median (°C)",
                          description="Median temperature of the region (°C)")
    min: FloatProperty(name="Min (°C)",
                       description="Lowest temperature in the region (°C)")
    max: FloatProperty(name="Max (°C)",
                       description="Highest temperature in the region (°C)")
    std: FloatProperty(name="Std (K)",
                       description="Standard deviation of the region's temperatures (K, a "
                                   "difference: the same number in °C)")
    mean_K: kelvin_companion("mean", "Mean (°C)",
                             "Area-weighted mean temperature of the region (°C)")
    median_K: kelvin_companion("median", "Median (°C)", "Median temperature of the region (°C)")
    min_K: kelvin_companion("min", "Min (°C)", "Lowest temperature in the region (°C)")
    max_K: kelvin_companion("max", "Max (°C)", "Highest temperature in the region (°C)")


def _preset_items(self, context):
    return [("CUSTOM", "Custom", "Type the emissivity")] + [
        (k, k, f"ε = {v['emissivity']:.3g} ({v['source']})") for k, v in sorted(PRESETS.items())]


def _apply_preset(self, context):
    if self.preset != "CUSTOM":
        self.emissivity = PRESETS[self.preset]["emissivity"]


class Thermal3DMaterialEmissivity(bpy.types.PropertyGroup):
    material: StringProperty(name="Material", description="Material of the source mesh")
    preset: EnumProperty(name="Preset", items=_preset_items, update=_apply_preset,
                         description="Emissivity from the table of building materials")
    emissivity: FloatProperty(name="ε", default=0.95, min=0.01, max=1.0, precision=3,
                              description="Emissivity of this material's surfaces, (0, 1]")


class Thermal3DRadiometrySettings(bpy.types.PropertyGroup):
    emissivity: FloatProperty(name="Emissivity", default=0.95, min=0.01, max=1.0, precision=3,
                              description="Emissivity of surfaces without a material entry")
    reflected_C: FloatProperty(name="Reflected T (°C)", default=20.0, min=-273.15, max=3000.0,
                               description="Reflected apparent temperature (ASTM E1862)")
    reflected_K: kelvin_companion("reflected_C", "Reflected T (°C)",
                                  "Reflected apparent temperature (ASTM E1862)",
                                  min=-273.15, max=3000.0)
    image_emissivity: FloatProperty(name="Image ε", default=1.0, min=0.01, max=1.0,
                                    precision=3,
                                    description="Emissivity the images were computed with")
    use_image_reflected: BoolProperty(name="Image Reflected T", default=False,
                                      description="The images were computed with another "
                                                  "reflected temperature")
    image_reflected_C: FloatProperty(name="Image Reflected T (°C)", default=20.0,
                                     min=-273.15, max=3000.0,
                                     description="Reflected T the images were computed with (°C)")
    image_reflected_K: kelvin_companion("image_reflected_C", "Image Reflected T (°C)",
                                        "Reflected T the images were computed with (°C)",
                                        min=-273.15, max=3000.0)
    model: EnumProperty(name="Model", default="BAND",
                        items=[("BAND", "8-14 µm Band", "Planck radiance over the LWIR band"),
                               ("BROADBAND", "Broadband", "Stefan-Boltzmann, σT⁴")],
                        description="Radiometric model of the correction")
    use_atmosphere: BoolProperty(name="Atmosphere", default=False,
                                 description="Correct the atmospheric transmission over each "
                                             "texel's camera distance (FLIR model)")
    atmosphere_C: FloatProperty(name="Air T (°C)", default=10.0, min=-100.0, max=100.0,
                                description="Air temperature between camera and surface (°C)")
    atmosphere_K: kelvin_companion("atmosphere_C", "Air T (°C)",
                                   "Air temperature between camera and surface (°C)",
                                   min=-100.0, max=100.0)
    humidity: FloatProperty(name="Humidity (%)", default=70.0, min=0.0, max=100.0,
                            description="Relative humidity of the air (%)")
    view_angle: BoolProperty(name="View-Angle Emissivity", default=False,
                             description="Emissivity at each texel's view angle")
    view_angle_model: EnumProperty(
        name="Angle Model", default="FRESNEL", items=[
            ("FRESNEL", "Fresnel", "Fresnel model from the normal emissivity"),
            ("GLASS_TABLE", "Glass (IEC TS 62446-3)",
             "The IEC table of glass emissivity by angle")],
        description="Emissivity against view angle: Fresnel from the normal emissivity, or "
                    "the IEC TS 62446-3 glass table")
    materials: CollectionProperty(type=Thermal3DMaterialEmissivity,
                                  description="Emissivity per mesh material")
    materials_index: IntProperty(description="The active entry of the material list")


_MEASUREMENT_KINDS = [("SPOT", "Spot", "The temperature at a point"),
                      ("BOX", "Box", "Statistics of the pixels in a rectangle"),
                      ("ELLIPSE", "Ellipse", "Statistics of the pixels in an ellipse"),
                      ("LINE", "Line", "A temperature profile along a line")]


class Thermal3DMeasurement(bpy.types.PropertyGroup):
    """One measurement on a camera's thermogram (addon.inspection.measurements): its kind,
    its positions in pixels (centres at +0.5, rows top-down as the TIFF) and its readouts
    (°C; std in K), with its link to the model (JSON)."""

    name: StringProperty(name="Name", description="Name of the measurement")
    kind: EnumProperty(name="Kind", items=_MEASUREMENT_KINDS, default="SPOT",
                       description="Spot, box, ellipse or line")
    u0: FloatProperty(name="u0", description="First position, pixels from the left edge")
    v0: FloatProperty(name="v0", description="First position, pixels from the top edge")
    u1: FloatProperty(name="u1", description="Second position, pixels from the left edge")
    v1: FloatProperty(name="v1", description="Second position, pixels from the top edge")
    T: FloatProperty(name="T (°C)", default=float("nan"), description="Spot temperature (°C)")
    n: IntProperty(name="Pixels", description="Pixels (or line samples) with a temperature")
    n_nan: IntProperty(name="No Data", description="Pixels (or samples) without a temperature")
    min: FloatProperty(name="Min (°C)", default=float("nan"), description="Lowest (°C)")
    max: FloatProperty(name="Max (°C)", default=float("nan"), description="Highest (°C)")
    mean: FloatProperty(name="Mean (°C)", default=float("nan"), description="Mean (°C)")
    std: FloatProperty(name="Std (K)", default=float("nan"),
                       description="Standard deviation (K, a difference)")
    median: FloatProperty(name="Median (°C)", default=float("nan"), description="Median (°C)")
    hot: FloatVectorProperty(name="Hot Spot", size=3, default=(float("nan"),) * 3,
                             description="Position (u, v px) and temperature (°C) of the "
                                         "hottest pixel or sample")
    cold: FloatVectorProperty(name="Cold Spot", size=3, default=(float("nan"),) * 3,
                              description="Position (u, v px) and temperature (°C) of the "
                                          "coldest pixel or sample")
    length_px: FloatProperty(name="Length (px)", default=float("nan"),
                             description="Length of a line (pixels)")
    readout_json: StringProperty(description="The readouts in full precision (JSON, "
                                             "addon.inspection.measurements.measure)")
    profile_json: StringProperty(description="A line's profile (JSON: distance_px, u, v, T)")
    link_json: StringProperty(description="The link to the model (JSON, "
                                          "addon.inspection.measurements.link_pixel)")


class Thermal3DThermogram(bpy.types.PropertyGroup):
    """A survey camera's thermogram (Object.thermal3d_thermogram): its temperatures as a
    float image (°C, Non-Color, packed), the colour image shown, where they come from, the
    image's hot and cold pixels and the measurements on it."""

    image: PointerProperty(type=bpy.types.Image, name="Temperatures",
                           description="The temperatures (°C) as a Non-Color float image")
    display: PointerProperty(type=bpy.types.Image, name="Display",
                             description="The thermogram in the palette, shown in the Image "
                                         "Editor")
    source: StringProperty(name="Source", description="The radiometric image read")
    units: StringProperty(name="Units", description="How its values became °C")
    range_min: FloatProperty(name="Min", description="Bottom of the palette (°C)")
    range_max: FloatProperty(name="Max", description="Top of the palette (°C)")
    hot: FloatVectorProperty(name="Hot Spot", size=3, default=(float("nan"),) * 3,
                             description="The image's hottest pixel (u, v px) and its °C")
    cold: FloatVectorProperty(name="Cold Spot", size=3, default=(float("nan"),) * 3,
                              description="The image's coldest pixel (u, v px) and its °C")
    show_extremes: BoolProperty(name="Hot and Cold Spots", default=True,
                                description="Mark the image's hottest and coldest pixels, and "
                                            "those of each area")
    show_points: BoolProperty(name="3D Points", default=True,
                              description="Mark where the model's measurement points fall in "
                                          "this image")
    measurements: CollectionProperty(type=Thermal3DMeasurement,
                                     description="The measurements on this thermogram")
    index: IntProperty(name="Active Measurement", default=0,
                       description="The active measurement")


#: The extension's package ("bl_ext.<repository>.thermal3d", or a checkout's name).
PACKAGE = __name__.rsplit(".", 2)[0]


class Thermal3DPreferences(bpy.types.AddonPreferences):
    """Edit > Preferences > Add-ons > Thermal 3D: where DJI's Thermal SDK is."""

    bl_idname = PACKAGE

    dji_sdk: StringProperty(
        name="DJI Thermal SDK", subtype="DIR_PATH", default="",
        description="Folder of DJI's Thermal SDK (dji_thermal_sdk_..., with utility/bin): "
                    "needed to read DJI R-JPEGs (H20T, M30T, M3T, H30T); not shipped with "
                    "Thermal 3D, as DJI's licence does not allow it")

    def draw(self, context):
        self.layout.prop(self, "dji_sdk")


def dji_sdk_folder(context) -> str | None:
    """The DJI Thermal SDK folder set in the preferences (absolute), or None."""
    addon = context.preferences.addons.get(PACKAGE)
    path = getattr(getattr(addon, "preferences", None), "dji_sdk", "") if addon else ""
    return bpy.path.abspath(path) if path else None


classes = (Thermal3DIsothermBand, Thermal3DAlarm, Thermal3DDisplaySettings, Thermal3DRegion,
           Thermal3DMaterialEmissivity, Thermal3DRadiometrySettings, Thermal3DMeasurement,
           Thermal3DThermogram, Thermal3DPreferences)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.Scene.thermal3d_display = PointerProperty(type=Thermal3DDisplaySettings)
    bpy.types.Scene.thermal3d_regions = CollectionProperty(type=Thermal3DRegion)
    bpy.types.Scene.thermal3d_regions_index = IntProperty(default=0)
    bpy.types.Scene.thermal3d_radiometry = PointerProperty(type=Thermal3DRadiometrySettings)
    bpy.types.Object.thermal3d_thermogram = PointerProperty(type=Thermal3DThermogram)


def unregister():
    del bpy.types.Object.thermal3d_thermogram
    for name in ("thermal3d_radiometry", "thermal3d_regions_index", "thermal3d_regions",
                 "thermal3d_display"):
        delattr(bpy.types.Scene, name)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
