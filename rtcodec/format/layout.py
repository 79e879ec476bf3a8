"""Fixed byte layouts, declared once as ``construct`` structures, and what is derived from them.

A layout is a ``construct.Struct`` of named fixed-size fields (integers, floats, arrays of them,
byte strings). :func:`field_offsets` gives each field's offset, for error messages that name where
a bad value sits; :func:`fixed_fields` lists ``(name, offset, size, struct format)`` for tools that
annotate bytes (the golden vectors' hex dumps).
"""

from __future__ import annotations

import construct as cs

__all__ = ["field_offsets", "fixed_fields"]


def fixed_fields(layout: cs.Struct) -> list[tuple[str, int, int, str | None]]:
    """``(name, offset, size, format)`` per field in order; ``format`` is the ``struct`` format of
    one value (``"<I"``, ``"<d"``; an array's element format repeated), or None for bytes."""
    out, offset = [], 0
    for field in layout.subcons:
        size = field.sizeof()
        inner = field.subcon
        if isinstance(inner, cs.FormatField):
            fmt = inner.fmtstr
        elif isinstance(inner, cs.Array) and isinstance(inner.subcon, cs.FormatField):
            element = inner.subcon.fmtstr
            fmt = element[0] + element[1:] * inner.count
        else:
            fmt = None
        out.append((field.name, offset, size, fmt))
        offset += size
    return out


def field_offsets(layout: cs.Struct) -> dict[str, int]:
    """Each field's byte offset from the start of ``layout``."""
    return {name: offset for name, offset, _, _ in fixed_fields(layout)}
