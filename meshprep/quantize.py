"""Normal encodings: what a glTF file stores, and the unit normals its reader sees.

A tag is about the normals a reader draws with, so refinement and tagging measure cos φ
on the normals each reader model sees (:func:`readers`): the stored integers decoded and
scaled to unit length (a vertex shader normalizes what it dequantizes; the interpolated
normal is then the one the tag's polynomial normalizes); in a pose, what the skin or morph
targets move is the decoded normal before that scaling (:func:`decoded_readers`). Encodings:

- ``float`` (32 bits): float32 components, as today (:func:`meshprep.normals.as_float32`);
- ``snorm`` (``bits`` 8 to 16): each component rounded to the nearest multiple of
  ``1 / (2^(bits-1) - 1)``, stored as normalized ``int8`` (8 bits) or ``int16``
  (``KHR_mesh_quantization``; fewer than 16 bits in an ``int16`` are shifted up, so the
  direction is the ``bits``-bit one);
- ``octahedral`` (``bits`` 2 to 16): ``EXT_meshopt_compression``'s OCTAHEDRAL filter,
  encoded by meshoptimizer's encoder and decoded as its clients' decoder does
  (:func:`meshprep.io.gltf_codecs.octahedral`) to normalized ``int8`` (up to 8 bits) or
  ``int16`` components.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.normals import unit_length

SCHEMES = ("float", "snorm", "octahedral")
#: The ``--normal-bits`` choices; 32 is float.
NORMAL_BITS = (8, 10, 12, 16, 32)


@dataclass(frozen=True)
class NormalEncoding:
    """How a file stores normals: ``scheme`` of :data:`SCHEMES`, ``bits`` of precision."""

    scheme: str = "float"
    bits: int = 32

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES or (self.scheme == "float") != (self.bits == 32) or \
                not 2 <= self.bits <= 32:
            raise MeshprepError(f"normal encoding {self.scheme} with {self.bits} bits is not "
                                "one meshprep writes")

    @property
    def dtype(self) -> np.dtype:
        """The stored component type: float32, int8 or int16."""
        if self.scheme == "float":
            return np.dtype(np.float32)
        return np.dtype(np.int8 if self.bits <= 8 else np.int16)

    @property
    def quantized(self) -> bool:
        return self.scheme != "float"


FLOAT = NormalEncoding()


def keeps_stored(encoding: NormalEncoding, own: NormalEncoding) -> bool:
    """Whether an output written with ``encoding`` keeps the stored normals of the
    vertices refinement left alone, bit for bit: the input's own per-component
    encoding (an octahedral one is encoded afresh for every vertex)."""
    return encoding == own and encoding.scheme == "snorm"


def for_bits(bits: int, meshopt: bool) -> NormalEncoding:
    """The encoding ``--normal-bits bits`` names: float for 32; octahedral when the output
    is meshopt-compressed (what its clients decode cheapest), per component otherwise."""
    if bits not in NORMAL_BITS:
        raise MeshprepError(f"normal bits {bits!r} is not one of {', '.join(map(str, NORMAL_BITS))}")
    if bits == 32:
        return FLOAT
    return NormalEncoding("octahedral" if meshopt else "snorm", bits)


def encode(normals: np.ndarray, encoding: NormalEncoding) -> np.ndarray:
    """(n, 3) unit float64 normals as stored: (n, 3) of ``encoding.dtype`` (the accessor's
    values; for octahedral, the decoded integers the filter gives a client)."""
    if encoding.scheme == "float":
        return normals.astype(np.float32)
    if encoding.scheme == "snorm":
        top = (1 << (encoding.bits - 1)) - 1
        shift = 1 << (8 * encoding.dtype.itemsize - encoding.bits)
        return (np.clip(np.rint(normals * top), -top, top) * shift).astype(encoding.dtype)
    from meshprep.io.gltf_codecs import octahedral
    return octahedral(octahedral_code(normals, encoding))[:, :3]


def octahedral_code(normals: np.ndarray, encoding: NormalEncoding) -> np.ndarray:
    """(n, 4) rows of ``encoding.dtype``: meshoptimizer's OCTAHEDRAL encoding of
    ``normals`` (the data an ``EXT_meshopt_compression`` stream holds)."""
    from meshprep.io.gltf_codecs import require_meshopt
    meshopt = require_meshopt()
    values = np.zeros((len(normals), 4), np.float32)
    values[:, :3] = normals
    rows = meshopt.encode_filter_oct(values, 4 * encoding.dtype.itemsize, encoding.bits)
    return np.ascontiguousarray(rows).view(encoding.dtype).reshape(len(normals), 4)


def decode(stored: np.ndarray, encoding: NormalEncoding) -> np.ndarray:
    """Stored normals (:func:`encode`) as a reader dequantizes them: (n, 3) float64."""
    if encoding.scheme == "float":
        return stored.astype(np.float64)
    top = float(np.iinfo(encoding.dtype).max)
    return np.maximum(stored.astype(np.float64) / top, -1.0)


def readers(normals: np.ndarray, encoding: NormalEncoding) -> list[np.ndarray]:
    """The unit normals (n, 3) float64 each modelled reader sees of ``normals`` written
    with ``encoding``: :func:`decoded_readers` scaled to unit length."""
    return [unit_length(decoded) for decoded in decoded_readers(normals, encoding)]


def decoded_readers(normals: np.ndarray, encoding: NormalEncoding) -> list[np.ndarray]:
    """The normals (n, 3) float64 each modelled reader decodes of ``normals`` written with
    ``encoding``, before any scaling (what a skin or morph target moves): :func:`decode`
    of :func:`encode`; for octahedral normals also what meshoptimizer's native decoder
    (the ``meshopt`` package's, as native engines link it) makes of the same stream, which
    differs from the WebAssembly one on some normals."""
    if encoding.scheme != "octahedral":
        return [decode(encode(normals, encoding), encoding)]
    from meshprep.io.gltf_codecs import require_meshopt
    meshopt = require_meshopt()
    code = octahedral_code(normals, encoding)
    stride = 4 * encoding.dtype.itemsize
    rows = np.ascontiguousarray(code).view(np.uint8).reshape(len(code), stride)
    native = meshopt.decode_gltf_buffer(meshopt.encode_gltf_buffer(rows, "ATTRIBUTES"),
                                        len(code), stride, "ATTRIBUTES", "OCTAHEDRAL")
    native = np.ascontiguousarray(native).view(encoding.dtype).reshape(len(code), 4)[:, :3]
    return [decode(encode(normals, encoding), encoding), decode(native, encoding)]
