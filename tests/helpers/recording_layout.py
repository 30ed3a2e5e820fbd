"""A stand-in for bpy's UILayout that records what a panel's draw() puts in it, so panels
can be tested in background mode (where no UI is drawn)."""

from __future__ import annotations


class RecordingLayout:
    """Records operator(), prop(), label(), menu() calls; row/column/box/split nest."""

    def __init__(self, log=None, enabled=True):
        self.log = [] if log is None else log
        self.enabled = enabled
        self.active = True
        self.alert = False
        self.use_property_split = False
        self.use_property_decorate = False
        self.scale_x = self.scale_y = 1.0

    def _child(self, *_a, **_k):
        return RecordingLayout(self.log, self.enabled)

    row = column = box = split = column_flow = grid_flow = _child

    def operator(self, idname, text=None, icon=None, **kw):
        self.log.append(("operator", idname, text))
        return _OpProps()

    def prop(self, data, prop, text=None, **kw):
        self.log.append(("prop", type(data).__name__, prop, text))

    def label(self, text="", icon=None, **kw):
        self.log.append(("label", text))

    def operator_menu_enum(self, idname, prop, text=None, icon=None, **kw):
        self.log.append(("operator", idname, text))

    def menu(self, idname, text=None, **kw):
        self.log.append(("menu", idname, text))

    def separator(self, **kw):
        pass

    def template_list(self, *a, **kw):
        self.log.append(("template_list",) + tuple(str(x) for x in a[:2]))

    def operators(self):
        return [e[1] for e in self.log if e[0] == "operator"]

    def labels(self):
        return [e[1] for e in self.log if e[0] == "label"]


class _OpProps:
    def __setattr__(self, k, v):
        object.__setattr__(self, k, v)


class FakePanel:
    """The `self` a Panel.draw() sees: just a layout."""

    def __init__(self):
        self.layout = RecordingLayout()
