"""Benchmark the base-mesh codec against Draco and zstd; prints markdown tables.

    python tools/bench_basemesh.py [--data DIR] [--repeat K]      # from the repository root

Meshes: every file under DATA/static (triangulated by trimesh, ``process=False``), frame 0 of
every DATA/anim/*/*.npz and the meshes of DATA/anim/*/*.glb (bind pose). Columns (bits are per input vertex):

- ``draco N``: vertices Draco's default mode gives back (it merges vertices at equal positions, so
  its default-mode numbers are for a smaller mesh whenever ``draco N < N``);
- ``conn``: our connectivity (valence stream + copies + remainder), canonical order;
- ``draco conn``: Draco edgebreaker at 1 quantisation bit (an upper bound of its connectivity:
  DracoPy reports no breakdown, and the 1-bit geometry costs almost nothing);
- ``geo B``: our geometry at B bits, ``step = max extent / (2**B - 1)``; ``draco geo B``: Draco's
  size at B bits minus its 1-bit size;
- ``order``: our cost of keeping the user's vertex and face order (order="input" minus "canonical");
  ``draco order``: Draco ``preserve_order=True`` size minus its default size, at 11 bits;
- ``ours KB`` / ``draco KB``: whole payload at 11 bits with the user's order kept (Draco:
  preserve_order=True); ``zstd idx KB``: zstd -19 of the int32 face index array alone;
- ``enc`` / ``dec``: our median encode / decode seconds at 11 bits, order="input".
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import trimesh
import zstandard

from rtcodec.mesh import decode_base_mesh, encode_base_mesh

try:
    import DracoPy
except ImportError:  # optional peer
    DracoPy = None

BITS = (8, 11, 14)
# The manifold (or nearly manifold) meshes of the summary table: the libigl meshes but the two tiny
# ones, fixed_top.ply, the three animation base meshes and the two glTF characters.
MANIFOLD_SET = (
    "3holes.off",
    "beetle.off",
    "bumpy.off",
    "bunny.off",
    "camelhead.off",
    "cow.off",
    "decimated-knight.off",
    "fertility.off",
    "halftunnel.off",
    "horse_quad.obj",
    "lion.off",
    "fixed_top.ply",
    "chickenCrossing.npz[0]",
    "horse-gallop.npz[0]",
    "pcow.npz[0]",
    "CesiumMan.glb[0]",
    "Fox.glb[0]",
)


def load_meshes(data: Path):
    meshes = []
    for path in sorted((data / "static").glob("*/*")):
        if path.suffix.lower() in (".txt", ".md"):
            continue
        mesh = trimesh.load(path, process=False, force="mesh")
        meshes.append((path.name, np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)))
    for path in sorted((data / "anim").glob("*/*.npz")):
        with np.load(path) as npz:
            meshes.append((path.name + "[0]", npz["vertices"][0].astype(np.float64), npz["faces"].astype(np.int64)))
    for path in sorted((data / "anim").glob("*/*.glb")):  # bind-pose meshes, split at UV seams
        for index, mesh in enumerate(trimesh.load(path, process=False).dump()):
            meshes.append(
                (f"{path.name}[{index}]", np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64))
            )
    return meshes


def step_for(vertices: np.ndarray, bits: int) -> float:
    extent = float(np.ptp(vertices, axis=0).max())
    return (extent if extent > 0 else 1.0) / (2**bits - 1)


def draco_blob(vertices, faces, bits, preserve_order=False):
    if DracoPy is None or len(faces) == 0:
        return None
    try:
        return DracoPy.encode(
            vertices, faces, quantization_bits=bits, compression_level=10, preserve_order=preserve_order
        )
    except DracoPy.EncodingFailedException:  # Draco refuses some meshes (all faces degenerate)
        return None


def draco_size(vertices, faces, bits, preserve_order=False):
    blob = draco_blob(vertices, faces, bits, preserve_order)
    return None if blob is None else len(blob)


def draco_point_count(vertices, faces):
    """Vertices Draco's default mode returns (it merges vertices at equal positions)."""
    blob = draco_blob(vertices, faces, 11)
    return None if blob is None else len(DracoPy.decode(blob).points)


def timed(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times)


def fmt(x, digits=2):
    return "-" if x is None else f"{x:.{digits}f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    meshes = load_meshes(args.data)
    head = ["mesh", "N", "F", "draco N", "conn", "draco conn"]
    head += [f"geo {b}" for b in BITS] + [f"draco geo {b}" for b in BITS]
    head += ["order", "draco order", "ours KB", "draco KB", "zstd idx KB", "enc s", "dec s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    sums = {"conn": [], "dconn": [], "geo11": [], "dgeo11": []}
    manifold = []  # (name, conn, draco conn, {bits: geo}, {bits: draco geo}) in bytes
    for name, v, f in meshes:
        n = len(v)
        per_v = 8.0 / n
        canon = {b: encode_base_mesh(v, f, step=step_for(v, b), order="canonical") for b in BITS}
        kept, enc_s = timed(lambda v=v, f=f: encode_base_mesh(v, f, step=step_for(v, 11), order="input"), args.repeat)
        (pos, faces), dec_s = timed(
            lambda kept=kept, n=n, f=f: decode_base_mesh(kept.payload, max_vertex_count=n, max_face_count=len(f)),
            args.repeat,
        )
        if not (np.array_equal(faces, f) and np.array_equal(pos, kept.positions)):
            print(f"ROUND TRIP FAILED: {name}", file=sys.stderr)
            return 1
        conn = canon[11].connectivity_size * per_v
        d1 = draco_size(v, f, 1)
        dgeo = {
            b: (None if d1 is None or draco_size(v, f, b) is None else (draco_size(v, f, b) - d1) * per_v) for b in BITS
        }
        d11 = draco_size(v, f, 11)
        d11_kept = draco_size(v, f, 11, preserve_order=True)
        order = (len(kept.payload) - len(canon[11].payload)) * per_v
        dorder = None if d11 is None or d11_kept is None else (d11_kept - d11) * per_v
        zidx = len(zstandard.ZstdCompressor(level=19).compress(f.astype(np.int32).tobytes())) / 1024
        dn = draco_point_count(v, f)
        row = [
            name,
            str(n),
            str(len(f)),
            "-" if dn is None else str(dn),
            fmt(conn),
            fmt(None if d1 is None else d1 * per_v),
        ]
        row += [fmt(canon[b].geometry_size * per_v) for b in BITS] + [fmt(dgeo[b]) for b in BITS]
        row += [
            fmt(order),
            fmt(dorder),
            fmt(len(kept.payload) / 1024),
            fmt(None if d11_kept is None else d11_kept / 1024),
            fmt(zidx),
            fmt(enc_s, 3),
            fmt(dec_s, 3),
        ]
        print("| " + " | ".join(row) + " |")
        if name in MANIFOLD_SET and d1 is not None and all(dgeo[b] is not None for b in BITS):
            manifold.append(
                (
                    name,
                    canon[11].connectivity_size,
                    d1,
                    {b: canon[b].geometry_size for b in BITS},
                    {b: draco_size(v, f, b) - d1 for b in BITS},
                    dec_s,
                )
            )
        if d1 is not None and dgeo[11] is not None:
            sums["conn"].append(canon[11].connectivity_size)
            sums["dconn"].append(d1)
            sums["geo11"].append(canon[11].geometry_size)
            sums["dgeo11"].append(d11 - d1)
    if sums["conn"]:
        print()
        print(
            f"Totals over meshes Draco accepts: connectivity {sum(sums['conn'])} B vs Draco <= "
            f"{sum(sums['dconn'])} B; geometry at 11 bits {sum(sums['geo11'])} B vs Draco "
            f"{sum(sums['dgeo11'])} B"
        )
    if manifold:
        print()
        print(f"Summary over the {len(manifold)} manifold meshes (bytes; 'wins' = meshes where ours <= Draco):")
        print()
        print("| | ours | Draco | wins |")
        print("|---|---|---|---|")
        wins = sum(m[1] <= m[2] for m in manifold)
        print(f"| connectivity | {sum(m[1] for m in manifold)} | <= {sum(m[2] for m in manifold)} | {wins} |")
        for b in BITS:
            ours = sum(m[3][b] for m in manifold)
            theirs = sum(m[4][b] for m in manifold)
            wins = sum(m[3][b] <= m[4][b] for m in manifold)
            print(f"| geometry {b} bits | {ours} | {theirs} | {wins} |")
        losses = [f"{m[0]} at {b} bits ({m[3][b]} vs {m[4][b]} B)" for m in manifold for b in BITS if m[3][b] > m[4][b]]
        print()
        print("Geometry above Draco: " + ("; ".join(losses) if losses else "none"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
