"""OBJ materials (``.mtl``) kept through a conversion: read beside the OBJ, written beside
an OBJ output with their textures, turned into glTF PBR materials with the images
embedded (GLB) or written beside the output (``.gltf``), so that no output refers back
into the input's folder.

A material is kept as its ``.mtl`` statements, ``{name: [(keyword, rest), ...]}``, and
the folder its texture paths resolve from. The glTF conversion follows what the usual
converters (obj2gltf, trimesh) do with the traditional model: ``Kd`` (and ``map_Kd``)
is the base colour, ``d`` (or ``1 - Tr``) its alpha (``alphaMode`` ``BLEND`` below 1),
``Ns`` the roughness as trimesh's ``SimpleMaterial.to_pbr`` converts it
(``(2 / (Ns + 2)) ** 0.25``), metallic 0, ``Ke``/``map_Ke`` the emission,
``map_Bump``/``bump``/``norm`` the normal texture.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from meshprep.errors import MeshprepError
from meshprep.io.common import input_file, read_input

#: Statements whose argument ends in a file (options such as ``-bm 1`` may come first).
MAP_KEYWORDS = ("map_ka", "map_kd", "map_ks", "map_ke", "map_ns", "map_d", "map_bump", "bump",
                "norm", "disp", "decal", "refl", "map_pr", "map_pm", "map_ps")
#: Image MIME types by file suffix.
MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
        ".webp": "image/webp", ".ktx2": "image/ktx2"}
#: Options of map statements with the number of values they take.
_MAP_OPTIONS = {"-blendu": 1, "-blendv": 1, "-bm": 1, "-boost": 1, "-cc": 1, "-clamp": 1,
                "-imfchan": 1, "-mm": 2, "-o": 3, "-s": 3, "-t": 3, "-texres": 1, "-type": 1}


@dataclass
class Library:
    """The materials of an OBJ's ``mtllib`` files: statements by material name, and the
    folder each material's texture paths resolve from."""

    materials: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    folders: dict[str, Path] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)  # the .mtl files read


def read_library(obj_path: Path, names: list[str]) -> Library:
    """The materials of the ``mtllib`` files ``names`` (resolved from the OBJ's folder);
    a missing library is skipped, as viewers do (the groups keep their names)."""
    library = Library()
    for name in names:
        file = input_file(obj_path, name)  # (inside the input's folder tree, an input)
        if not file.is_file():
            continue
        try:
            text = read_input(file).decode("utf-8", "replace")
        except OSError as error:
            raise MeshprepError(f"{file}: cannot read: {error.strerror or error}") from error
        library.files.append(file)
        current = None
        for line in text.splitlines():
            keyword, _, rest = line.strip().partition(" ")
            if not keyword or keyword.startswith("#"):
                continue
            if keyword == "newmtl":
                current = rest.strip()
                library.materials[current] = []
                library.folders[current] = file.parent
            elif current is not None:
                library.materials[current].append((keyword, rest.strip()))
    return library


def map_file(rest: str) -> tuple[str, str]:
    """A map statement's options and its file name: ``"-bm 0.5 a b.png"`` gives
    ``("-bm 0.5", "a b.png")`` (a file name may hold spaces)."""
    words = rest.split()
    at = 0
    while at < len(words) and words[at] in _MAP_OPTIONS:
        at += 1 + _MAP_OPTIONS[words[at]]
    return " ".join(words[:at]), " ".join(words[at:])


def texture_files(library: Library) -> dict[str, Path]:
    """Every texture reference of the library that names an existing file -> that file
    (references are ``material/keyword`` keys' files as written)."""
    found = {}
    for name, statements in library.materials.items():
        for keyword, rest in statements:
            if keyword.lower() in MAP_KEYWORDS:
                reference = map_file(rest)[1].replace("\\", "/")
                if not reference:
                    continue
                # (resolved as from a file in the material's folder: its tree, an input)
                file = input_file(library.folders[name] / "_", reference)
                if file.is_file():
                    found[reference] = file
    return found


def placed_textures(library: Library, target: Path) -> tuple[dict[str, str], dict[Path, bytes]]:
    """Where the textures of an output at ``target`` live: each reference -> the path it
    has from the output's folder, and the files to write there.

    A texture already inside the output's folder is referred to where it is; any other
    is copied beside the output under its own name — or refers to the file of that name
    there that holds the same bytes (an earlier output's copy); a number is added to the
    name where another file has it — so the output never refers back into the input's
    folder and no file is overwritten."""
    folder = target.parent.resolve()
    names, files = {}, {}
    for reference, file in texture_files(library).items():
        source = file.resolve()
        if folder in source.parents:
            names[reference] = source.relative_to(folder).as_posix()
            continue
        payload = read_input(file)
        name, number = source.name, 1
        while True:
            placed = target.parent / name
            if files.get(placed, payload) == payload and not placed.is_file() or \
                    placed.is_file() and placed.read_bytes() == payload:
                break
            number += 1
            name = f"{source.stem}-{number}{source.suffix}"
        names[reference] = name
        if not placed.is_file():
            files[placed] = payload
    return names, files


def mtl_text(library: Library, names: dict[str, str], used: list[str]) -> str:
    """The ``.mtl`` of an OBJ output: the materials ``used``, their texture references
    replaced by ``names`` (:func:`placed_textures`)."""
    lines = ["# written by meshprep"]
    for material in used:
        if material not in library.materials:
            continue
        lines.append(f"newmtl {material}")
        for keyword, rest in library.materials[material]:
            if keyword.lower() in MAP_KEYWORDS:
                options, reference = map_file(rest)
                rest = " ".join(filter(None, [options, names.get(reference.replace("\\", "/"),
                                                                 reference)]))
            lines.append(f"{keyword} {rest}")
    return "\n".join(lines) + "\n"


def _numbers(statements: list[tuple[str, str]], keyword: str) -> list[float] | None:
    for key, rest in statements:
        if key.lower() == keyword:
            try:
                return [float(word) for word in rest.split()]
            except ValueError:
                return None
    return None


def gltf_material(name: str, statements: list[tuple[str, str]], texture: callable) -> dict:
    """The glTF material of one ``.mtl`` material (see the module docstring);
    ``texture(reference)``: the glTF texture index of a map's file, or None."""
    maps = {key.lower(): map_file(rest)[1].replace("\\", "/") for key, rest in statements
            if key.lower() in MAP_KEYWORDS}
    diffuse = (_numbers(statements, "kd") or [1.0, 1.0, 1.0])[:3]
    diffuse += diffuse[-1:] * (3 - len(diffuse))
    alpha = _numbers(statements, "d")
    transparency = _numbers(statements, "tr")
    opacity = alpha[0] if alpha else (1.0 - transparency[0]) if transparency else 1.0
    pbr: dict = {"baseColorFactor": [*diffuse, opacity], "metallicFactor": 0.0}
    shininess = _numbers(statements, "ns")
    if shininess:
        pbr["roughnessFactor"] = (2.0 / (max(shininess[0], 0.0) + 2.0)) ** 0.25
    material: dict = {"name": name, "pbrMetallicRoughness": pbr}
    if (index := texture(maps.get("map_kd"))) is not None:
        pbr["baseColorTexture"] = {"index": index}
    for keyword in ("norm", "map_bump", "bump"):
        if (index := texture(maps.get(keyword))) is not None:
            material["normalTexture"] = {"index": index}
            break
    emission = _numbers(statements, "ke")
    if emission and any(emission[:3]):
        material["emissiveFactor"] = (emission[:3] + emission[-1:] * 2)[:3]
    if (index := texture(maps.get("map_ke"))) is not None:
        material["emissiveTexture"] = {"index": index}
        material.setdefault("emissiveFactor", [1.0, 1.0, 1.0])
    if opacity < 1.0:
        material["alphaMode"] = "BLEND"
    return material
