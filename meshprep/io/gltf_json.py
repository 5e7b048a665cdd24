"""glTF JSON to a pygltflib document, at the speed of the JSON parser (issue 19).

pygltflib decodes its dataclasses through dataclasses_json, which looks up every field's
type hints again for every object: about 0.7 ms per node, 70 s for a scene of 100,000
nodes. :func:`document` builds the same ``GLTF2`` from the parsed JSON with one plan
per class, made once from the same type hints, and applies the same rules as
dataclasses_json (with ``infer_missing``, as ``GLTF2.gltf_from_json`` and
``load_from_bytes`` call it):

- a key the class has no field for is dropped, a missing field takes its default, an
  explicit ``null`` stays None;
- ``int``/``float``/``str``/``bool`` values not of their type are converted by calling
  the type (``float(1)``, ``str(5)``), items of lists in turn; objects are shallow
  copied, their values kept as parsed (``Dict[str, Any]``);
- a null item of a list of objects stays None;
- a primitive's non-empty ``attributes`` become ``pygltflib.Attributes``, morph targets
  stay dicts.

``tests/test_gltf_json.py`` holds it equal to pygltflib's own decoding, field by field
and type by type, on every sample file and on JSON of odd types.
"""

from __future__ import annotations

import dataclasses
import json
import re
import typing
from collections.abc import Callable

import orjson
import pygltflib

_LONG_NUMBER = re.compile(r"\d{19}")
_PLANS: dict[type, tuple[dict, list, dict]] = {}


def parse(text: bytes | str) -> object:
    """The JSON value of ``text`` (UTF-8), as the standard library reads it.

    orjson reads it, unless orjson would read it otherwise: it refuses ``NaN``, infinite
    numbers and lone surrogates, and reads integers outside [-2⁶³, 2⁶⁴) as floats, so
    text with a run of 19 digits or more goes to the standard library, as does text
    orjson refuses: what is accepted or refused, and as what, is unchanged.

    Raises
    ------
    ValueError
        not JSON (or not UTF-8)
    RecursionError
        nested too deep for the standard library
    """
    if isinstance(text, bytes):
        text = text.decode("utf-8")  # as pygltflib decodes it (a BOM is not JSON)
    if _LONG_NUMBER.search(text):
        return json.loads(text)
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


def document(source: object) -> pygltflib.GLTF2:
    """The pygltflib ``GLTF2`` of parsed glTF JSON ``source`` (a dict), equal to
    ``pygltflib.GLTF2.gltf_from_json`` of its text. Shares no dict or list with
    ``source`` but the values of ``extensions`` and ``extras`` objects."""
    result = _decode(pygltflib.GLTF2, source)
    for mesh in result.meshes:  # (pygltflib's own step after dataclasses_json)
        for primitive in mesh.primitives:
            if primitive.attributes:
                primitive.attributes = pygltflib.Attributes(**primitive.attributes)
    return result


def _decode(cls: type, values: object) -> object:
    """An instance of dataclass ``cls`` from a JSON object."""
    defaults, factories, converters = _PLANS.get(cls) or _plan(cls)
    kwargs = defaults.copy()
    for name, factory in factories:
        kwargs[name] = factory()
    for name, value in values.items():  # (AttributeError where not an object)
        convert = converters.get(name)
        if convert is not None:
            kwargs[name] = None if value is None else convert(value)
    return cls(**kwargs)


def _plan(cls: type) -> tuple[dict, list, dict]:
    """``(defaults, (name, default factory) pairs, name -> converter)`` of dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    plan = ({f.name: f.default for f in fields if f.default_factory is dataclasses.MISSING},
            [(f.name, f.default_factory) for f in fields
             if f.default_factory is not dataclasses.MISSING],
            {f.name: _converter(hints[f.name]) for f in fields})
    _PLANS[cls] = plan
    return plan


def _converter(hint: object) -> Callable:
    """The function dataclasses_json applies to a non-null value of type ``hint``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Union:  # Optional[X]: None was handled by the caller
        inner = _converter(next(a for a in args if a is not type(None)))
        return lambda value: None if value is None else inner(value)
    if origin is list and args[0] in _SCALARS:  # (node transforms: one comprehension)
        kind = args[0]
        return lambda value: [x if isinstance(x, kind) else kind(x) for x in value]
    if origin is list:
        item = _converter(args[0])
        return lambda value: [item(x) for x in value]
    if origin is dict:  # Dict[str, Any]: keys are JSON's strings, values as parsed
        return lambda value: dict(zip(value.keys(), value.values()))
    if dataclasses.is_dataclass(hint):
        return lambda value: None if value is None else _decode(hint, value)
    if hint in _SCALARS:
        return lambda value: value if isinstance(value, hint) else hint(value)
    return lambda value: value  # Any, and pygltflib.Attributes (converted after)


_SCALARS = (int, float, str, bool)
