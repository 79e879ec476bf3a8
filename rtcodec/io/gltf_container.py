"""glTF 2.0 containers: the JSON document, GLB chunks, buffers and typed accessors.

Reads ``.gltf`` (JSON with external ``.bin`` files or base64 ``data:`` URIs) and ``.glb``
(12-byte header, a JSON chunk, an optional BIN chunk; other chunks skipped). Every offset and
length the file declares is checked against the bytes actually present before it is used, so a
bad file raises :class:`~rtcodec.errors.InputFileError`, never ``IndexError``.

:func:`read_accessor` returns an accessor's elements as a ``(count, components)`` array with
``byteStride``, matrix column padding, sparse substitution and ``normalized`` integer
conversion applied as the glTF 2.0 specification (section 3.6, 3.11) requires.
"""

from __future__ import annotations

import base64
import binascii
import json
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputFileError, UnsupportedInputError, describe
from ._files import require_file

__all__ = ["GltfDocument", "load_gltf", "read_accessor", "get_list", "get_item", "get_index"]

GLB_MAGIC = b"glTF"
GLB_HEADER = struct.Struct("<4sII")
GLB_CHUNK_HEADER = struct.Struct("<II")
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

COMPONENT_DTYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
TYPE_SHAPES = {  # type -> (columns, rows); a vector is one column
    "SCALAR": (1, 1),
    "VEC2": (1, 2),
    "VEC3": (1, 3),
    "VEC4": (1, 4),
    "MAT2": (2, 2),
    "MAT3": (3, 3),
    "MAT4": (4, 4),
}
MAX_ZERO_FILLED_VALUES = 2**26  # accessors without a bufferView hold no bytes to bound them
NORMALIZE_DIVISORS = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


@dataclass
class GltfDocument:
    """The parsed JSON and the bytes of each buffer."""

    json: dict[str, Any]
    buffers: list[bytes]
    path: Path

    def error(self, what: str, **details: Any) -> InputFileError:
        return InputFileError(describe(what, path=self.path, **details))


def get_list(owner: dict[str, Any], key: str, doc: GltfDocument, where: str) -> list[Any]:
    """``owner[key]`` as a list ([] when absent), or raise."""
    value = owner.get(key, [])
    if not isinstance(value, list):
        raise doc.error(f"{where}.{key} must be an array", found=type(value).__name__)
    return value


def get_index(
    owner: dict[str, Any], key: str, doc: GltfDocument, where: str, collection: str, *, required: bool = True
) -> int | None:
    """``owner[key]`` checked as an index into the top-level array ``collection``."""
    if key not in owner:
        if required:
            raise doc.error(f"{where} lacks required property {key!r}")
        return None
    value = owner[key]
    items = get_list(doc.json, collection, doc, "glTF")
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < len(items):
        raise doc.error(
            f"{where}.{key} is not a valid {collection} index",
            expected=f"an integer in [0, {len(items)})",
            found=repr(value),
        )
    return value


def get_item(doc: GltfDocument, collection: str, index: int) -> dict[str, Any]:
    """``doc.json[collection][index]`` checked to be an object."""
    items = get_list(doc.json, collection, doc, "glTF")
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(items):
        raise doc.error(f"{collection} index out of range", expected=f"[0, {len(items)})", found=repr(index))
    item = items[index]
    if not isinstance(item, dict):
        raise doc.error(f"{collection}[{index}] must be an object", found=type(item).__name__)
    return item


def _get_int(
    owner: dict[str, Any], key: str, default: int | None, doc: GltfDocument, where: str, *, minimum: int = 0
) -> int:
    value = owner.get(key, default)
    if value is None:
        raise doc.error(f"{where} lacks required property {key!r}")
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise doc.error(f"{where}.{key} must be an integer >= {minimum}", found=repr(value))
    return value


def _split_glb(data: bytes, path: Path) -> tuple[bytes, bytes | None]:
    if len(data) < GLB_HEADER.size:
        raise InputFileError(
            describe("GLB header is truncated", expected="12 bytes", found=f"{len(data)} bytes", path=path)
        )
    magic, version, length = GLB_HEADER.unpack_from(data)
    if magic != GLB_MAGIC:
        raise InputFileError(
            describe("not a GLB file", expected=repr(GLB_MAGIC), found=repr(magic), offset=0, path=path)
        )
    if version != 2:
        raise UnsupportedInputError(describe("unsupported GLB version", expected=2, found=version, offset=4, path=path))
    if length != len(data):
        raise InputFileError(
            describe(
                "GLB length field does not match the file size",
                expected=f"{len(data)} bytes",
                found=f"{length} bytes",
                offset=8,
                path=path,
            )
        )
    offset = GLB_HEADER.size
    json_chunk: bytes | None = None
    bin_chunk: bytes | None = None
    chunk_index = 0
    while offset < length:
        if offset + GLB_CHUNK_HEADER.size > length:
            raise InputFileError(describe("GLB chunk header is truncated", offset=offset, path=path))
        chunk_length, chunk_type = GLB_CHUNK_HEADER.unpack_from(data, offset)
        start = offset + GLB_CHUNK_HEADER.size
        if start + chunk_length > length:
            raise InputFileError(
                describe(
                    "GLB chunk is truncated",
                    expected=f"{chunk_length} bytes",
                    found=f"{length - start} bytes",
                    offset=offset,
                    path=path,
                )
            )
        if chunk_index == 0:
            if chunk_type != CHUNK_JSON:
                raise InputFileError(
                    describe(
                        "first GLB chunk must be JSON",
                        expected=hex(CHUNK_JSON),
                        found=hex(chunk_type),
                        offset=offset,
                        path=path,
                    )
                )
            json_chunk = data[start : start + chunk_length]
        elif chunk_index == 1 and chunk_type == CHUNK_BIN:
            bin_chunk = data[start : start + chunk_length]
        offset = start + chunk_length
        chunk_index += 1
    if json_chunk is None:
        raise InputFileError(describe("GLB file has no JSON chunk", path=path))
    return json_chunk, bin_chunk


def _load_buffer(
    doc_json: dict[str, Any], index: int, buffer: Any, base: Path, path: Path, bin_chunk: bytes | None
) -> bytes:
    where = f"buffers[{index}]"
    if not isinstance(buffer, dict):
        raise InputFileError(describe(f"{where} must be an object", path=path))
    byte_length = buffer.get("byteLength")
    if isinstance(byte_length, bool) or not isinstance(byte_length, int) or byte_length < 1:
        raise InputFileError(
            describe(f"{where}.byteLength must be a positive integer", found=repr(byte_length), path=path)
        )
    uri = buffer.get("uri")
    if uri is None:
        if index != 0 or bin_chunk is None:
            raise InputFileError(describe(f"{where} has no uri and there is no GLB BIN chunk", path=path))
        data = bin_chunk
    elif not isinstance(uri, str):
        raise InputFileError(describe(f"{where}.uri must be a string", path=path))
    elif uri.startswith("data:"):
        header, _, payload = uri.partition(",")
        if not header.endswith(";base64"):
            raise UnsupportedInputError(
                describe(f"{where}: only base64 data URIs are read", found=repr(header[:60]), path=path)
            )
        try:
            data = base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError) as error:
            raise InputFileError(describe(f"{where}: bad base64 data URI ({error})", path=path)) from error
    else:
        parsed = urllib.parse.urlparse(uri)
        if parsed.scheme or parsed.netloc:
            raise UnsupportedInputError(
                describe(f"{where}: only relative file URIs are read", found=repr(uri), path=path)
            )
        buffer_path = base / urllib.parse.unquote(parsed.path)
        if not buffer_path.is_file():
            raise InputFileError(describe(f"{where}: buffer file not found", path=buffer_path))
        try:
            data = buffer_path.read_bytes()
        except OSError as error:
            raise InputFileError(describe(f"cannot read buffer ({error.strerror})", path=buffer_path)) from error
    if len(data) < byte_length:
        raise InputFileError(
            describe(
                f"{where} is shorter than its byteLength",
                expected=f"{byte_length} bytes",
                found=f"{len(data)} bytes",
                path=path,
            )
        )
    return data[:byte_length]


def load_gltf(path: str | Path) -> GltfDocument:
    """Parse a ``.gltf`` or ``.glb`` file and load all its buffers."""
    path = Path(path)
    require_file(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InputFileError(describe(f"cannot read file ({error.strerror})", path=path)) from error
    bin_chunk = None
    if data[:4] == GLB_MAGIC or path.suffix.lower() == ".glb":
        data, bin_chunk = _split_glb(data, path)
    try:
        document = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise InputFileError(describe(f"glTF JSON is not valid ({error})", path=path)) from error
    if not isinstance(document, dict):
        raise InputFileError(describe("glTF JSON must be an object", path=path))
    asset = document.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str) or not version.startswith("2."):
        raise UnsupportedInputError(
            describe("unsupported glTF version", expected="2.x", found=repr(version), path=path)
        )
    buffers_json = document.get("buffers", [])
    if not isinstance(buffers_json, list):
        raise InputFileError(describe("glTF buffers must be an array", path=path))
    buffers = [_load_buffer(document, i, b, path.parent, path, bin_chunk) for i, b in enumerate(buffers_json)]
    return GltfDocument(document, buffers, path)


def _component_type(
    owner: dict[str, Any], doc: GltfDocument, where: str, allowed: tuple[int, ...] = tuple(COMPONENT_DTYPES)
) -> int:
    value = owner.get("componentType")
    if value not in allowed or isinstance(value, bool):
        raise doc.error(f"{where}.componentType is not valid", expected=f"one of {allowed}", found=repr(value))
    return int(value)


def _view_bytes(doc: GltfDocument, view_index: int, where: str) -> tuple[bytes, int, int, int | None]:
    """(buffer, view start, view length, byteStride) of a bufferView, bounds-checked."""
    view = get_item(doc, "bufferViews", view_index)
    view_where = f"bufferViews[{view_index}]"
    buffer_index = get_index(view, "buffer", doc, view_where, "buffers")
    buffer = doc.buffers[buffer_index]
    start = _get_int(view, "byteOffset", 0, doc, view_where)
    length = _get_int(view, "byteLength", None, doc, view_where, minimum=1)
    if start + length > len(buffer):
        raise doc.error(
            f"{view_where} ends past its buffer (used by {where})",
            expected=f"end <= {len(buffer)}",
            found=f"end {start + length}",
        )
    stride = view.get("byteStride")
    if stride is not None:
        if isinstance(stride, bool) or not isinstance(stride, int) or not 4 <= stride <= 252 or stride % 4:
            raise doc.error(
                f"{view_where}.byteStride is not valid", expected="a multiple of 4 in [4, 252]", found=repr(stride)
            )
    return buffer, start, length, stride


def _strided_elements(
    buffer: bytes, offset: int, count: int, stride: int, dtype: np.dtype, columns: int, rows: int, column_stride: int
) -> np.ndarray:
    array = np.ndarray(
        (count, columns, rows),
        dtype=dtype,
        buffer=buffer,
        offset=offset,
        strides=(stride, column_stride, dtype.itemsize),
    )
    return np.array(array).reshape(count, columns * rows)


def read_accessor(doc: GltfDocument, index: int, *, where: str, as_float: bool = True) -> np.ndarray:
    """Elements of accessor ``index`` as ``(count, components)``.

    With ``as_float`` the result is float64 and normalized integers are mapped to [0, 1] or
    [-1, 1] as the spec says; otherwise the stored integer or float type is kept.
    Matrices come out column-major (16 values per MAT4 element, as stored).
    """
    accessor = get_item(doc, "accessors", index)
    acc_where = f"accessors[{index}] ({where})"
    component_type = _component_type(accessor, doc, acc_where)
    dtype = COMPONENT_DTYPES[component_type]
    type_name = accessor.get("type")
    if type_name not in TYPE_SHAPES:
        raise doc.error(f"{acc_where}.type is not valid", expected=" ".join(TYPE_SHAPES), found=repr(type_name))
    columns, rows = TYPE_SHAPES[type_name]
    components = columns * rows
    count = _get_int(accessor, "count", None, doc, acc_where, minimum=1)
    normalized = bool(accessor.get("normalized", False))
    if normalized and component_type not in NORMALIZE_DIVISORS:
        raise doc.error(
            f"{acc_where}: normalized is only valid for 8- and 16-bit integers", found=f"componentType {component_type}"
        )
    column_size = dtype.itemsize * rows
    if columns > 1:
        column_size = (column_size + 3) // 4 * 4  # matrix columns start on 4-byte boundaries
    element_size = column_size * columns
    view_index = get_index(accessor, "bufferView", doc, acc_where, "bufferViews", required=False)
    if view_index is None:
        if count * components > MAX_ZERO_FILLED_VALUES:
            raise UnsupportedInputError(
                describe(
                    f"{acc_where} declares more zero-filled values than this reader allocates",
                    expected=f"<= {MAX_ZERO_FILLED_VALUES}",
                    found=count * components,
                    path=doc.path,
                )
            )
        values = np.zeros((count, components), dtype=dtype)
    else:
        buffer, view_start, view_length, view_stride = _view_bytes(doc, view_index, acc_where)
        offset = _get_int(accessor, "byteOffset", 0, doc, acc_where)
        stride = view_stride or element_size
        if stride < element_size:
            raise doc.error(
                f"{acc_where}: byteStride is smaller than an element", expected=f">= {element_size}", found=stride
            )
        end = offset + stride * (count - 1) + element_size
        if end > view_length:
            raise doc.error(
                f"{acc_where} reads past the end of bufferViews[{view_index}]",
                expected=f"<= {view_length} bytes",
                found=f"{end} bytes",
            )
        values = _strided_elements(buffer, view_start + offset, count, stride, dtype, columns, rows, column_size)
    sparse = accessor.get("sparse")
    if sparse is not None:
        values = _apply_sparse(doc, sparse, values, dtype, element_size, columns, rows, column_size, acc_where)
    if not as_float:
        return values
    result = values.astype(np.float64)
    if normalized:
        result /= NORMALIZE_DIVISORS[component_type]
        if dtype.kind == "i":
            np.maximum(result, -1.0, out=result)
    return result


def _apply_sparse(
    doc: GltfDocument,
    sparse: Any,
    values: np.ndarray,
    dtype: np.dtype,
    element_size: int,
    columns: int,
    rows: int,
    column_size: int,
    where: str,
) -> np.ndarray:
    where = f"{where}.sparse"
    if not isinstance(sparse, dict):
        raise doc.error(f"{where} must be an object")
    sparse_count = _get_int(sparse, "count", None, doc, where, minimum=1)
    if sparse_count > len(values):
        raise doc.error(f"{where}.count exceeds the accessor count", expected=f"<= {len(values)}", found=sparse_count)
    indices_json = sparse.get("indices")
    values_json = sparse.get("values")
    if not isinstance(indices_json, dict) or not isinstance(values_json, dict):
        raise doc.error(f"{where} needs 'indices' and 'values' objects")
    index_type = _component_type(indices_json, doc, f"{where}.indices", (5121, 5123, 5125))
    index_dtype = COMPONENT_DTYPES[index_type]
    parts = []
    for part, item_dtype, item_size, cols, rws, col_size in (
        (indices_json, index_dtype, index_dtype.itemsize, 1, 1, index_dtype.itemsize),
        (values_json, dtype, element_size, columns, rows, column_size),
    ):
        part_where = f"{where}.{'indices' if part is indices_json else 'values'}"
        view_index = get_index(part, "bufferView", doc, part_where, "bufferViews")
        buffer, view_start, view_length, _ = _view_bytes(doc, view_index, part_where)
        offset = _get_int(part, "byteOffset", 0, doc, part_where)
        end = offset + item_size * sparse_count
        if end > view_length:
            raise doc.error(
                f"{part_where} reads past the end of bufferViews[{view_index}]",
                expected=f"<= {view_length} bytes",
                found=f"{end} bytes",
            )
        parts.append(
            _strided_elements(buffer, view_start + offset, sparse_count, item_size, item_dtype, cols, rws, col_size)
        )
    indices = parts[0][:, 0].astype(np.int64)
    if np.any(indices >= len(values)) or np.any(np.diff(indices) <= 0):
        raise doc.error(
            f"{where}.indices must be strictly increasing and below the count",
            expected=f"< {len(values)}",
            found=f"max {int(indices.max())}",
        )
    values = values.copy()
    values[indices] = parts[1]
    return values
