"""meshprep in Blender: check or refine the selected meshes, and export glTF with a check.

What Blender does to a meshprep output, and why this add-on exists: Blender's glTF
importer keeps a mesh's ``extras`` as custom properties, but its exporter writes them back
only with *Include > Custom Properties* (``export_extras=True``); and it does not write the
file's normals back as they were: Blender stores custom split normals in its own
compressed form (per face corner, re-normalized, merged where corners agree) and the
exporter derives the written normals (and morph-target normal deltas) from that, so a
tag kept byte for byte can describe normals that are no longer there. So: export with
extras, then check; where a tag is false, refine the exported file again.

Operators (F3 search "meshprep"):

- ``meshprep.check_selected``: the selected meshes, exported to a temporary GLB with
  extras, checked by :func:`meshprep.check.check_file`; a false tag is a warning in
  Blender's report, and untagged meshes are listed.
- ``meshprep.refine_selected``: the selected meshes refined to Θ through
  :func:`meshprep.pipeline.refine_file` and imported back in their place (tagged).
- ``meshprep.export_checked``: File > Export as glTF with extras, then the written file
  checked, each false tag a warning.

Install: Edit > Preferences > Add-ons > Install from disk (this file), with meshprep
importable by Blender's Python (``pip install meshprep`` into it, or ``PYTHONPATH``).
Headless (``pip install bpy``): :func:`roundtrip` and ``python meshprep_blender.py IN OUT``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import bpy

bl_info = {
    "name": "meshprep",
    "author": "meshprep",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "F3: meshprep",
    "description": "Check and refine meshprep tags (extras.meshprep) of glTF meshes",
    "category": "Import-Export",
}

#: The lines of the last check an operator reported (for scripts and tests).
LAST_REPORT: list[str] = []


def export_glb(path: str, selected_only: bool = False) -> None:
    """Write the scene (or the selection) as GLB with extras: the tag goes with it."""
    bpy.ops.export_scene.gltf(filepath=str(path), export_format="GLB", export_extras=True,
                              use_selection=selected_only)


def check_report(path: str) -> tuple[list[str], bool]:
    """The lines ``meshprep check`` prints for ``path``, and whether every tag is true."""
    from meshprep.check import check_file, format_entry

    result = check_file(path)
    return [line for entry in result["meshes"] for line in format_entry(path, entry)], result["ok"]


def _report(operator, lines: list[str], ok: bool) -> None:
    LAST_REPORT[:] = lines
    for line in lines:
        operator.report({"INFO" if line.endswith("untagged") else "WARNING"}, line)
    if ok:
        operator.report({"INFO"}, "meshprep: every tag is true")


class MESHPREP_OT_check_selected(bpy.types.Operator):
    """Check the meshprep tags of the selected meshes as a glTF reader sees them"""

    bl_idname = "meshprep.check_selected"
    bl_label = "meshprep: check selected"

    def execute(self, context):
        with tempfile.TemporaryDirectory() as folder:
            path = str(Path(folder) / "selected.glb")
            export_glb(path, selected_only=True)
            lines, ok = check_report(path)
        _report(self, lines, ok)
        return {"FINISHED"}


class MESHPREP_OT_refine_selected(bpy.types.Operator):
    """Refine the selected meshes to Θ with meshprep and put the tagged result in their place"""

    bl_idname = "meshprep.refine_selected"
    bl_label = "meshprep: refine selected"

    theta: bpy.props.FloatProperty(name="Θ", default=0.875, min=-1.0, max=1.0)

    def execute(self, context):
        from meshprep.pipeline import RefineSettings, refine_file

        old = list(context.selected_objects)
        with tempfile.TemporaryDirectory() as folder:
            source, target = Path(folder) / "in.glb", Path(folder) / "out.glb"
            export_glb(str(source), selected_only=True)
            refine_file(source, target, RefineSettings(theta=self.theta))
            for obj in old:
                bpy.data.objects.remove(obj, do_unlink=True)
            bpy.ops.import_scene.gltf(filepath=str(target))
            lines, ok = check_report(str(target))
        _report(self, lines, ok)
        return {"FINISHED"}


class MESHPREP_OT_export_checked(bpy.types.Operator):
    """Export glTF with extras, then check every meshprep tag of the written file"""

    bl_idname = "meshprep.export_checked"
    bl_label = "meshprep: export glTF and check"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        export_glb(self.filepath)
        lines, ok = check_report(self.filepath)
        _report(self, lines, ok)
        return {"FINISHED"}


CLASSES = (MESHPREP_OT_check_selected, MESHPREP_OT_refine_selected, MESHPREP_OT_export_checked)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister() -> None:
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)


def roundtrip(source: str, target: str) -> tuple[list[str], bool]:
    """The headless recipe: import ``source`` into an empty scene, export ``target`` with
    extras, check it. Returns the check's lines and whether every tag is true."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(source))
    export_glb(target)
    return check_report(target)


if __name__ == "__main__":  # python meshprep_blender.py IN.glb OUT.glb
    report, every_true = roundtrip(sys.argv[1], sys.argv[2])
    print("\n".join(report))
    sys.exit(0 if every_true else 1)
