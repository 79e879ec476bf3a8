"""``rtinfo``: what an .rtb file holds, from its chunk headers (no frame is decoded)."""

from __future__ import annotations

import argparse
import json
import sys

from .common import STDIO, add_version, format_size, one_line, run

__all__ = ["main", "build_parser", "format_report"]

PROG = "rtinfo"

EPILOG = """\
examples:
  rtinfo walk.rtb                  summary, windows and chunk table
  rtinfo walk.rtb --json           the same as JSON (rtcodec.stream.inspect.inspect())
  cat walk.rtb | rtinfo -

Every chunk's CRC-32 is checked; a mismatch is shown in the table and makes the
exit status 1. Any other defect is reported on one line, exit status 1.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Describe an .rtb file without decoding its frames.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("input", metavar="FILE", help=".rtb file, or - for stdin")
    parser.add_argument("--json", action="store_true", help="print JSON instead of tables")
    parser.add_argument(
        "--max-windows",
        type=int,
        default=20,
        metavar="N",
        help="windows listed in the table (default 20; the JSON lists all)",
    )
    add_version(parser, PROG)
    return parser


def _table(header: list[str], rows: list[list[object]], right: set[int]) -> list[str]:
    cells = [[str(c) for c in row] for row in rows]
    widths = [max([len(h)] + [len(r[i]) for r in cells]) for i, h in enumerate(header)]

    def line(row):
        return "  ".join(
            c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=False))
        ).rstrip()

    return [line(header), line(["-" * w for w in widths])] + [line(r) for r in cells]


def format_report(info: dict, *, max_windows: int = 20) -> str:
    """The human-readable form of :func:`rtcodec.stream.inspect.inspect`'s dict."""
    raw_size = info["frame_count"] * info["vertex_count"] * 12
    ratio = raw_size / info["file_bytes"] if info["file_bytes"] else 0.0
    lines = [
        f"format         .rtb {info['format_version']}",
        f"vertices       {info['vertex_count']}   faces {info['face_count']}   frames {info['frame_count']} at "
        f"{info['fps']:g} fps" + (f", from {info['start_time']:g} s" if info.get("start_time") else ""),
        f"tolerance      {info['tol']:.6g} ({info['metric']})   smoothing sigma {info['sigma']} tau {info['tau']}",
        f"base           frame {info['base_frame_index']}, mesh codec {info['mesh_codec']}"
        + (f" (base-mesh version {info['mesh_version']})" if info.get("mesh_version") is not None else "")
        + f", vertex order {info['vertex_order']}, face order {info['face_order']}",
        f"size           {info['file_bytes']} bytes ({format_size(info['file_bytes'])}); raw float32 {raw_size} "
        f"bytes, ratio {ratio:.1f}:1",
        f"pieces         {info['big_pieces']} big, {info['small_pieces']} small vertices (sums over "
        f"{info['window_count']} windows)",
        f"transforms     {info['key_count']} kept = {info['rts_kept_percent']:.1f}% of pieces x frames",
    ]
    if info["metadata"]:
        lines.append("metadata       " + json.dumps(info["metadata"], sort_keys=True)[:200])
    lines.append("")
    windows = info["windows"]
    rows = [
        [
            i,
            w["first_frame"],
            w["frame_count"],
            w["pieces"],
            w["small_vertices"],
            w["keys"],
            w["keys_between"],
            f"{w['rts_kept_percent']:.1f}",
            w["size"],
        ]
        for i, w in enumerate(windows[:max_windows])
    ]
    lines += _table(
        ["window", "first", "frames", "pieces", "small", "keys", "between", "% RTs", "bytes"],
        rows,
        {0, 1, 2, 3, 4, 5, 7, 8},
    )
    if len(windows) > max_windows:
        lines.append(f"... {len(windows) - max_windows} more windows")
    lines.append("")
    per_tag = info["bytes_per_tag"]
    rows = [["(file header)", info["file_header_size"], f"{100 * info['file_header_size'] / info['file_bytes']:.1f}"]]
    rows += [[tag, size, f"{100 * size / info['file_bytes']:.1f}"] for tag, size in per_tag.items()]
    lines += _table(["tag", "bytes", "%"], rows, {1, 2})
    lines.append("")
    chunks = info["chunks"]
    shown = chunks if len(chunks) <= 3 * max_windows + 6 else chunks[: 3 * max_windows + 3] + chunks[-3:]
    lines += _table(CHUNK_COLUMNS, chunk_rows(shown), {1, 2, 3})
    if len(shown) < len(chunks):
        lines.append(f"({len(chunks) - len(shown)} chunks not shown; --json lists all)")
    return "\n".join(lines)


def chunk_rows(chunks: list[dict]) -> list[list[object]]:
    return [
        [
            c["tag"],
            c["offset"],
            c["size"],
            c["decoded_size"],
            c["codec"],
            "yes" if c["critical"] else "no",
            "ok" if c["crc_ok"] else "BAD",
        ]
        for c in chunks
    ]


CHUNK_COLUMNS = ["chunk", "offset", "bytes", "decoded", "codec", "critical", "crc"]


def info_main(args: argparse.Namespace) -> int:
    from ..errors import RtbFormatError
    from ..stream.inspect import inspect, list_chunks

    source = sys.stdin.buffer.read() if args.input == STDIO else args.input
    try:
        info = inspect(source, strict=False)
    except RtbFormatError:
        if not args.json:
            # show what the framing still tells, then let the caller print the error
            listing = list_chunks(source)
            if listing["chunks"]:
                print(f"damaged file: the chunks the framing shows ({listing['file_bytes']} bytes in all)")
                print("\n".join(_table(CHUNK_COLUMNS, chunk_rows(listing["chunks"]), {1, 2, 3})))
            sys.stdout.flush()
        raise
    if args.json:
        json.dump(info, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_report(info, max_windows=args.max_windows))
    for problem in info["problems"]:
        print(f"{PROG}: error: {one_line(problem)}", file=sys.stderr)
    return 1 if info["problems"] else 0


def main(argv: list[str] | None = None) -> int:
    return run(PROG, build_parser(), info_main, argv)


if __name__ == "__main__":
    sys.exit(main())
