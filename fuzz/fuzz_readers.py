#!/usr/bin/env python3
"""Fuzz the animation file readers (PC2, MDD, OBJ, glb, npz): only RtcodecError allowed out.

Run one format per process (the corpus folder is that format's)::

    .venv/bin/python fuzz/fuzz_readers.py pc2 fuzz/corpus/readers/pc2 -rss_limit_mb=512 -timeout=2 -max_total_time=300

:func:`fuzz_file` writes the bytes to a temporary file with the format's suffix and reads it
with ``rtcodec.io.read_animation`` (PC2 and MDD get a one-face mesh array, so a bad point count
is the reader's own error). ``tests/test_fuzz_corpus.py`` replays ``fuzz/corpus/readers/<format>/``.
``python fuzz/fuzz_readers.py --seed`` writes the seed files (deterministic).
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

if __name__ == "__main__" and "--seed" not in sys.argv:
    import atheris

    with atheris.instrument_imports(include=["rtcodec"]):
        import rtcodec.io as rio
        from rtcodec.errors import RtcodecError
else:
    import rtcodec.io as rio
    from rtcodec.errors import RtcodecError

SUFFIXES = {"pc2": ".pc2", "mdd": ".mdd", "obj": ".obj", "glb": ".glb", "npz": ".npz"}
CORPUS_DIR = Path(__file__).resolve().parent / "corpus" / "readers"
_MAX_VERTEX_DATA_SIZE = 64 << 20  # bytes of float32 frames a fuzz input may decode to


def fuzz_file(format_name: str, data: bytes) -> None:
    """Read ``data`` as a ``format_name`` file; raise if anything but RtcodecError escapes."""
    suffix = SUFFIXES[format_name]
    with tempfile.TemporaryDirectory(prefix="rtfuzz-") as folder:
        path = Path(folder) / f"input{suffix}"
        path.write_bytes(bytes(data))
        mesh = np.array([[0, 0, 0]], dtype=np.int32) if format_name in ("pc2", "mdd") else None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                source = rio.open_frames(path, mesh=mesh)
                frame_count = source.frame_count or 0
                if frame_count * source.vertex_count * 12 > _MAX_VERTEX_DATA_SIZE:
                    return  # a valid header the file size backs: reading it all is not a bug
                for _ in source:
                    pass
        except RtcodecError:
            return


# --- seeds -------------------------------------------------------------------------------


def write_seeds() -> None:
    import io
    import zipfile

    import rtcodec

    rng = np.random.default_rng(5)
    vertices = rng.normal(size=(3, 4, 3)).astype(np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    animation = rtcodec.Animation(vertices, faces, fps=24.0)
    with tempfile.TemporaryDirectory() as folder:
        for name in ("pc2", "mdd", "npz"):
            path = Path(folder) / f"seed{SUFFIXES[name]}"
            rio.write_animation(path, animation)
            data = path.read_bytes()
            if name == "npz":  # fixed zip timestamps: the seed must not change between runs
                with zipfile.ZipFile(io.BytesIO(data)) as archive:
                    members = {info.filename: archive.read(info) for info in archive.infolist()}
                sink = io.BytesIO()
                with zipfile.ZipFile(sink, "w", compression=zipfile.ZIP_STORED) as archive:
                    for member, content in members.items():
                        archive.writestr(zipfile.ZipInfo(member, date_time=(1980, 1, 1, 0, 0, 0)), content)
                data = sink.getvalue()
            (CORPUS_DIR / name).mkdir(parents=True, exist_ok=True)
            (CORPUS_DIR / name / "seed").write_bytes(data)
    obj_text = "# seed\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf 1 3 4\n"
    (CORPUS_DIR / "obj").mkdir(parents=True, exist_ok=True)
    (CORPUS_DIR / "obj" / "seed").write_bytes(obj_text.encode())
    (CORPUS_DIR / "glb").mkdir(parents=True, exist_ok=True)
    (CORPUS_DIR / "glb" / "seed").write_bytes(_tiny_animated_glb())


def _tiny_animated_glb() -> bytes:
    """A one-triangle glb whose node translates over 2 keys (LINEAR): accessors, a clip, a bake."""
    import json
    import struct

    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4").tobytes()
    indices = np.array([0, 1, 2], dtype="<u2").tobytes() + b"\x00\x00"
    times = np.array([0.0, 1.0], dtype="<f4").tobytes()
    moves = np.array([[0, 0, 0], [0, 0, 1]], dtype="<f4").tobytes()
    blob = positions + indices + times + moves
    views = []
    offset = 0
    for part in (positions, indices, times, moves):
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(part)})
        offset += len(part)
    views[1]["byteLength"] = 6
    document = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": views,
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"},
            {"bufferView": 2, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0], "max": [1]},
            {"bufferView": 3, "componentType": 5126, "count": 2, "type": "VEC3"},
        ],
        "animations": [
            {
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
                "samplers": [{"input": 2, "output": 3, "interpolation": "LINEAR"}],
            }
        ],
    }
    text = json.dumps(document, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\x00" * (-len(blob) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def main() -> None:
    if "--seed" in sys.argv:
        write_seeds()
        print(f"wrote seeds under {CORPUS_DIR}")
        return
    import atheris

    format_name = sys.argv.pop(1)
    if format_name not in SUFFIXES:
        raise SystemExit(f"first argument: one of {sorted(SUFFIXES)}")
    os.environ.setdefault("TMPDIR", tempfile.gettempdir())
    atheris.Setup(sys.argv, lambda data: fuzz_file(format_name, data))
    atheris.Fuzz()


if __name__ == "__main__":
    main()
