#!/usr/bin/env python3
"""Opens a `scene.usda` with Pixar's USD (PyPI `usd-core`), runs every registered validator (what
`usdchecker` runs in USD 25.x and later, through UsdValidation) and prints what the stage holds as JSON: stage metadata, the checker's findings, and per object
Xform its metadata attributes, parent prim and world position; the layers the stage composed
(a scene with external meshes references the catalog's per-asset layers), composition errors,
every texture file a shader names with whether it resolves, and which UsdPreviewSurface inputs
are fed by a texture.

    python3 tests/scripts/usd_check.py out/scene/scene.usda
"""
import json
import sys

from pxr import Usd, UsdGeom, UsdShade, UsdValidation


def main(path):
    stage = Usd.Stage.Open(path)
    registry = UsdValidation.ValidationRegistry()
    findings = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators()).Validate(stage)
    describe = lambda e: f"{e.GetName()}: {e.GetMessage()}"
    errors = [describe(e) for e in findings if e.GetType() == UsdValidation.ValidationErrorType.Error]
    warnings = [describe(e) for e in findings if e.GetType() == UsdValidation.ValidationErrorType.Warn]
    cache = UsdGeom.XformCache()
    objects = []
    meshes = 0
    materials = 0
    cameras = 0
    textures = []
    connected = set()
    for prim in stage.Traverse():
        if prim.IsA(UsdShade.Shader):
            shader = UsdShade.Shader(prim)
            if shader.GetIdAttr().Get() == "UsdPreviewSurface":
                connected.update(i.GetBaseName() for i in shader.GetInputs() if i.HasConnectedSource())
            file_input = shader.GetInput("file")
            if file_input:
                asset_path = file_input.Get()
                textures.append({"file": asset_path.path, "resolved": bool(asset_path.resolvedPath)})
        if prim.IsA(UsdGeom.Mesh):
            meshes += 1
        if prim.IsA(UsdShade.Material):
            materials += 1
        if prim.IsA(UsdGeom.Camera):
            cameras += 1
        asset = prim.GetAttribute("imaginarium:asset_id")
        if asset and asset.HasValue():
            world = cache.GetLocalToWorldTransform(prim).ExtractTranslation()
            parent = prim.GetParent()
            parent_id = parent.GetAttribute("imaginarium:object_id")
            objects.append({
                "path": str(prim.GetPath()),
                "object_id": prim.GetAttribute("imaginarium:object_id").Get(),
                "asset_id": asset.Get(),
                "category": prim.GetAttribute("imaginarium:category").Get(),
                "license": prim.GetAttribute("imaginarium:license").Get(),
                "parent_object": parent_id.Get() if parent_id and parent_id.HasValue() else None,
                "world": [world[0], world[1], world[2]],
                "bound_meshes": sum(1 for p in Usd.PrimRange(prim) if p.IsA(UsdGeom.Mesh)),
            })
    print(json.dumps({
        "up_axis": UsdGeom.GetStageUpAxis(stage),
        "meters_per_unit": UsdGeom.GetStageMetersPerUnit(stage),
        "default_prim": str(stage.GetDefaultPrim().GetPath()),
        "errors": errors,
        "warnings": warnings,
        "meshes": meshes,
        "materials": materials,
        "cameras": cameras,
        "layers": sorted(layer.identifier for layer in stage.GetUsedLayers() if not layer.anonymous),
        "composition_errors": [str(e) for e in getattr(stage, "GetCompositionErrors", lambda: [])()],
        "textures": textures,
        "surface_inputs_from_textures": sorted(connected),
        "objects": objects,
    }))


if __name__ == "__main__":
    main(sys.argv[1])
