"""Touma-Gotsman valence-driven conquest of closed oriented 2-manifold triangle meshes.

Both directions share :class:`Conquest`, the state machine of ``spec/base-mesh.md`` section 4:
active lists of *nodes* (one node per occurrence of a vertex on a list), each with its count of
free (not yet conquered) edges. A list is a cycle ``... -> f -> n -> ...``; the unconquered face
across the list edge ``f -> n`` is the face that contains the directed edge ``f -> n``. The focus
``f`` is the list's head; each step conquers the face ``(f, n, w)`` across ``f -> n``:

- ``w`` new: ``ADD valence(w)`` (the dummy vertex of a boundary loop: ``DUMMY valence``);
- ``w`` on the current list, ``d`` nodes after ``f``: ``SPLIT d x`` (``x`` free edges of ``w``
  go to the list split off, which is pushed on the stack);
- ``w`` on a stacked list: ``MERGE s e x`` (stack index, offset from that list's head, free edges
  of the first occurrence), which happens once per handle.

A node whose free count reaches 0 is closed at once (its last face is implied), so the
decoder needs no symbol for it. The encoder asks the real mesh which case holds; the decoder reads
it from the symbol stream: both then run the same state updates, so they cannot drift apart.
"""

from __future__ import annotations

import numpy as np

from rtcodec.errors import CorruptDataError, describe
from rtcodec.mesh.rangecoder import (
    AdaptiveModel,
    RangeDecoder,
    RangeEncoder,
    uint_model,
)

__all__ = ["ConnectivityResult", "decode_connectivity", "encode_connectivity"]

# Operation alphabet: ADD with valence 2 .. 2+VALENCE_SYMBOLS-1, then escapes.
VALENCE_SYMBOLS = 14
OP_ADD_ESCAPE = VALENCE_SYMBOLS
OP_DUMMY = VALENCE_SYMBOLS + 1
OP_SPLIT = VALENCE_SYMBOLS + 2
OP_MERGE = VALENCE_SYMBOLS + 3
OP_SYMBOLS = VALENCE_SYMBOLS + 4
_FIELD = "connectivity"


def _corrupt(what: str) -> CorruptDataError:
    return CorruptDataError(describe(what, field=_FIELD))


class Conquest:
    """Active lists and their updates. A list record is ``[head_node, length, list_id]``."""

    def __init__(self, track: bool) -> None:
        self.vert: list[int] = []
        self.free: list[int] = []
        self.nxt: list[int] = []
        self.prv: list[int] = []
        self.dead: list[bool] = []
        self.faces: list[int] = []  # flat triples, conquest order
        self.stack: list[list[int]] = []
        self.cur: list[int] = [0, 0, 0]
        self.track = track  # encoder bookkeeping: list ids and vertex occurrences
        self.lid: list[int] = []
        self.occ: dict[int, list[int]] = {}
        self.list_counter = 0

    def _node(self, v: int, free: int, lid: int) -> int:
        node = len(self.vert)
        self.vert.append(v)
        self.free.append(free)
        self.nxt.append(node)
        self.prv.append(node)
        self.dead.append(False)
        if self.track:
            self.lid.append(lid)
            self.occ.setdefault(v, []).append(node)
        return node

    def _kill(self, node: int) -> None:
        self.dead[node] = True
        if self.track:
            self.occ[self.vert[node]].remove(node)

    def start(self, a: int, b: int, c: int, free_a: int, free_b: int, free_c: int) -> None:
        """Conquer the first face (a, b, c) of a component; the list is a -> c -> b."""
        self.list_counter += 1
        lid = self.list_counter
        self.faces += (a, b, c)
        na = self._node(a, free_a, lid)
        nc = self._node(c, free_c, lid)
        nb = self._node(b, free_b, lid)
        nxt, prv = self.nxt, self.prv
        nxt[na], nxt[nc], nxt[nb] = nc, nb, na
        prv[na], prv[nc], prv[nb] = nb, na, nc
        self.cur = [na, 3, lid]
        self._cascade(self.cur, [nb, nc, na])

    def _cascade(self, rec: list[int], nodes: list[int]) -> None:
        """Close every node of list ``rec`` whose free count is 0, and what that closes in turn."""
        free, nxt, prv, vert, dead = self.free, self.nxt, self.prv, self.vert, self.dead
        work = nodes
        while work:
            x = work.pop()
            if dead[x] or free[x] != 0:
                continue
            p = prv[x]
            q = nxt[x]
            self.faces += (vert[p], vert[x], vert[q])
            if rec[1] == 3:
                if free[p] != 0 or free[q] != 0:
                    raise _corrupt("last face of an active list closes with free edges left")
                self._kill(p)
                self._kill(x)
                self._kill(q)
                rec[1] = 0
                return
            nxt[p] = q
            prv[q] = p
            self._kill(x)
            free[p] -= 1
            free[q] -= 1
            if free[p] < 0 or free[q] < 0:
                raise _corrupt("an active-list vertex has more faces than its valence")
            rec[1] -= 1
            if rec[0] == x:
                rec[0] = p
            work.append(q)
            work.append(p)

    def add(self, w: int, free_w: int) -> None:
        f = self.cur[0]
        n = self.nxt[f]
        vert = self.vert
        self.faces += (vert[f], vert[n], w)
        node = self._node(w, free_w, self.cur[2])
        self.nxt[f] = node
        self.prv[node] = f
        self.nxt[node] = n
        self.prv[n] = node
        free = self.free
        free[f] -= 1
        free[n] -= 1
        if free[f] < 0 or free[n] < 0:
            raise _corrupt("ADD on an active-list vertex without free edges")
        self.cur[1] += 1
        self._cascade(self.cur, [f, node, n])

    def split(self, distance: int, split_free: int, new_lid: int = 0) -> None:
        """Conquer (f, n, w) with w ``distance`` nodes after the focus f; push n .. w."""
        rec = self.cur
        length = rec[1]
        if distance < 3 or distance > length - 2:
            raise _corrupt(f"SPLIT offset {distance} outside 3..{length - 2}")
        nxt, prv, free, vert = self.nxt, self.prv, self.free, self.vert
        f = rec[0]
        n = nxt[f]
        o = f
        for _ in range(distance):
            o = nxt[o]
        w = vert[o]
        total = free[o] - 2
        if split_free < 0 or split_free > total:
            raise _corrupt(f"SPLIT free-edge count {split_free} outside 0..{total}")
        self.faces += (vert[f], vert[n], w)
        ak = prv[o]
        o1 = self._node(w, split_free, new_lid)
        prv[o1] = ak
        nxt[ak] = o1
        nxt[o1] = n
        prv[n] = o1
        nxt[f] = o
        prv[o] = f
        free[o] = total - split_free
        free[f] -= 1
        free[n] -= 1
        if free[f] < 0 or free[n] < 0:
            raise _corrupt("SPLIT at an active-list vertex without free edges")
        pushed = [n, distance, new_lid]
        rec[1] = length - distance + 1
        self._cascade(pushed, [o1, n])
        if pushed[1]:
            self.stack.append(pushed)
        self._cascade(rec, [o, f])

    def merge(self, stack_index: int, offset: int, first_free: int) -> None:
        """Conquer (f, n, w) with w ``offset`` nodes after the head of stacked list ``stack_index``."""
        if stack_index < 0 or stack_index >= len(self.stack):
            raise _corrupt(f"MERGE stack index {stack_index} outside 0..{len(self.stack) - 1}")
        other = self.stack.pop(stack_index)
        if offset < 0 or offset >= other[1]:
            raise _corrupt(f"MERGE offset {offset} outside 0..{other[1] - 1}")
        nxt, prv, free, vert = self.nxt, self.prv, self.free, self.vert
        o = other[0]
        for _ in range(offset):
            o = nxt[o]
        rec = self.cur
        f = rec[0]
        n = nxt[f]
        w = vert[o]
        total = free[o] - 2
        if first_free < 0 or first_free > total:
            raise _corrupt(f"MERGE free-edge count {first_free} outside 0..{total}")
        self.faces += (vert[f], vert[n], w)
        cj = prv[o]
        o2 = self._node(w, total - first_free, rec[2])
        prv[o2] = cj
        nxt[cj] = o2
        nxt[o2] = n
        prv[n] = o2
        nxt[f] = o
        prv[o] = f
        free[o] = first_free
        free[f] -= 1
        free[n] -= 1
        if free[f] < 0 or free[n] < 0:
            raise _corrupt("MERGE at an active-list vertex without free edges")
        rec[1] += other[1] + 1
        self._cascade(rec, [o2, o, n, f])

    def next_list(self) -> bool:
        """Make the next list current when the current one is done; False when none is left."""
        while self.cur[1] == 0:
            if not self.stack:
                return False
            self.cur = self.stack.pop()
        return True


class ConnectivityResult:
    """What the conquest produced, in the order the decoder produces it.

    ``vertex_order``: ids (input of the encoder) of the vertices in ADD order, dummies included
    (None when decoded); ``is_dummy`` flags per ADD; ``faces``: (T, 3) faces in ADD-order ids, in
    conquest order.
    """

    def __init__(self, vertex_order, is_dummy, faces):
        self.vertex_order = vertex_order
        self.is_dummy = is_dummy
        self.faces = faces


class _Models:
    def __init__(self) -> None:
        self.ops = [AdaptiveModel(OP_SYMBOLS) for _ in range(OP_SYMBOLS)]
        self.valence_escape = uint_model()
        self.dummy_valence = uint_model()
        self.split_offset = uint_model()
        self.split_free = uint_model()
        self.merge_index = uint_model()
        self.merge_offset = uint_model()
        self.merge_free = uint_model()


def _third_table(faces: np.ndarray, vertex_total: int) -> dict[int, int]:
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    n = np.int64(vertex_total)
    keys = np.concatenate([a * n + b, b * n + c, c * n + a])
    third = np.concatenate([c, a, b])
    return dict(zip(keys.tolist(), third.tolist(), strict=False))


def encode_connectivity(
    closed_faces: np.ndarray, vertex_total: int, dummy_start: int, real_face_count: int
) -> tuple[bytes, ConnectivityResult, int]:
    """Code a closed oriented manifold. Ids ``>= dummy_start`` are dummies; the first
    ``real_face_count`` faces are real (components start on them). Returns (bytes, result, component count).
    """
    coder = _ConquestCoder(np.asarray(closed_faces, np.int64), vertex_total, dummy_start)
    component_count = 0
    for a, b, c in coder.faces[:real_face_count].tolist():
        if coder.add_id[a] < 0:
            component_count += 1
            coder.code_component(a, b, c)
    data = coder.enc.finish()
    add_faces = np.asarray(coder.add_id, np.int64)[np.asarray(coder.st.faces, np.int64).reshape(-1, 3)]
    order = np.asarray(coder.order, np.int64)
    return data, ConnectivityResult(order, order >= dummy_start, add_faces), component_count


class _ConquestCoder:
    """The encoder's side of the conquest (spec/base-mesh.md 4): walks the active lists of
    :class:`Conquest` over ``faces`` and range-codes each step (ADD with its valence, DUMMY, SPLIT,
    MERGE)."""

    def __init__(self, faces: np.ndarray, vertex_total: int, dummy_start: int):
        self.faces = faces
        self.n_total = vertex_total
        self.dummy_start = dummy_start
        self.third = _third_table(faces, vertex_total)
        self.valence = np.bincount(faces.ravel(), minlength=vertex_total).tolist()
        self.enc = RangeEncoder()
        self.models = _Models()
        self.st = Conquest(track=True)
        self.add_id = [-1] * vertex_total  # ADD-order id of each vertex, -1 while unvisited
        self.order: list[int] = []
        self.context = 0

    def code_op(self, symbol: int) -> None:
        self.enc.encode(self.models.ops[self.context], symbol)
        self.context = symbol

    def code_add(self, v: int) -> None:
        val = self.valence[v]
        if v >= self.dummy_start:
            self.code_op(OP_DUMMY)
            self.enc.encode_uint(self.models.dummy_valence, val)
        elif val - 2 < VALENCE_SYMBOLS and val >= 2:
            self.code_op(val - 2)
        else:
            self.code_op(OP_ADD_ESCAPE)
            self.enc.encode_uint(self.models.valence_escape, val)
        self.add_id[v] = len(self.order)
        self.order.append(v)

    def fan_count(self, w: int, start: int, stop: int) -> int:
        """Vertices strictly between ``start`` and ``stop`` walking w's outgoing edges forward."""
        third, row = self.third, w * self.n_total
        count = 0
        r = third[row + start]
        limit = self.valence[w]
        while r != stop:
            count += 1
            if count > limit:
                raise RuntimeError("fan walk did not terminate; mesh is not manifold")
            r = third[row + r]
        return count

    def fan_has_face(self, node: int, w: int, f: int, n: int) -> bool:
        """Whether the face ``(w, f, n)`` lies in the fan of ``w`` between the neighbours of the
        active-list ``node`` (which of several occurrences of ``w`` the step meets)."""
        st, third, row = self.st, self.third, w * self.n_total
        q = st.vert[st.nxt[node]]
        p = st.vert[st.prv[node]]
        h = q
        for _ in range(self.valence[w] + 1):
            if h == p:
                return False
            h2 = third[row + h]
            if h == f and h2 == n:
                return True
            h = h2
        return False

    def code_component(self, a: int, b: int, c: int) -> None:
        """Conquer the component that the face ``(a, b, c)`` starts."""
        st, third, n_total, valence = self.st, self.third, self.n_total, self.valence
        self.context = 0
        self.code_add(a)
        self.code_add(b)
        self.code_add(c)
        st.start(a, b, c, valence[a] - 2, valence[b] - 2, valence[c] - 2)
        while st.next_list():
            rec = st.cur
            f_node = rec[0]
            n_node = st.nxt[f_node]
            f = st.vert[f_node]
            n = st.vert[n_node]
            w = third[f * n_total + n]
            if self.add_id[w] < 0:
                self.code_add(w)
                st.add(w, valence[w] - 2)
                continue
            candidates = st.occ[w]
            if len(candidates) == 1:
                o = candidates[0]
            else:
                o = next(c for c in candidates if self.fan_has_face(c, w, f, n))
            if st.lid[o] == rec[2]:
                self._split(n_node, o, w, n)
            else:
                self._merge(rec, o, w, f)

    def _split(self, n_node: int, o: int, w: int, n: int) -> None:
        """SPLIT: the distance from f to o; n .. o's predecessor relabelled as the pushed list."""
        st, models = self.st, self.models
        st.list_counter += 1
        new_lid = st.list_counter
        distance = 1
        node = n_node
        while node != o:
            st.lid[node] = new_lid
            node = st.nxt[node]
            distance += 1
        ak = st.vert[st.prv[o]]
        split_free = self.fan_count(w, n, ak)
        self.code_op(OP_SPLIT)
        self.enc.encode_uint(models.split_offset, distance - 3)
        self.enc.encode_uint(models.split_free, split_free)
        st.split(distance, split_free, new_lid)

    def _merge(self, rec, o: int, w: int, f: int) -> None:
        """MERGE: the stacked list holding o joins the current one at o's offset in it."""
        st, models = self.st, self.models
        stack_index = next(i for i, r in enumerate(st.stack) if r[2] == st.lid[o])
        other = st.stack[stack_index]
        offset = 0
        node = other[0]
        while node != o:
            node = st.nxt[node]
            offset += 1
        node = other[0]
        for _ in range(other[1]):
            st.lid[node] = rec[2]
            node = st.nxt[node]
        first_free = self.fan_count(w, st.vert[st.nxt[o]], f)
        self.code_op(OP_MERGE)
        self.enc.encode_uint(models.merge_index, len(st.stack) - 1 - stack_index)
        self.enc.encode_uint(models.merge_offset, offset)
        self.enc.encode_uint(models.merge_free, first_free)
        st.merge(stack_index, offset, first_free)


def decode_connectivity(
    data: bytes, *, offset: int, component_count: int, vertex_total: int, face_total: int
) -> ConnectivityResult:
    """Decode ``component_count`` components: exactly ``vertex_total`` ADDs (dummies included)
    and ``face_total`` faces, else :class:`CorruptDataError`."""
    dec = RangeDecoder(data, field=_FIELD, offset=offset)
    models = _Models()
    st = Conquest(track=False)
    is_dummy: list[bool] = []
    op_models = models.ops
    max_valence = face_total + 2

    def read_add(symbol: int) -> int:
        if symbol < VALENCE_SYMBOLS:
            val = symbol + 2
            is_dummy.append(False)
        elif symbol == OP_ADD_ESCAPE:
            val = dec.decode_uint(models.valence_escape)
            is_dummy.append(False)
        else:
            val = dec.decode_uint(models.dummy_valence)
            is_dummy.append(True)
        if val < 2 or val > max_valence:
            raise _corrupt(f"valence {val} outside 2..{max_valence}")
        if len(is_dummy) > vertex_total:
            raise _corrupt(f"connectivity adds more than the declared {vertex_total} vertices")
        return val - 2

    face_limit = 3 * face_total
    faces = st.faces
    for _ in range(component_count):
        context = 0
        frees = []
        for _ in range(3):
            symbol = dec.decode(op_models[context])
            context = symbol
            if symbol > OP_DUMMY:
                raise _corrupt("component does not start with three ADD symbols")
            frees.append(read_add(symbol))
        a = len(is_dummy) - 3
        st.start(a, a + 1, a + 2, frees[0], frees[1], frees[2])
        while st.next_list():
            if len(faces) > face_limit:
                raise _corrupt(f"connectivity produces more than the declared {face_total} faces")
            symbol = dec.decode(op_models[context])
            context = symbol
            if symbol <= OP_DUMMY:
                free_w = read_add(symbol)
                st.add(len(is_dummy) - 1, free_w)
            elif symbol == OP_SPLIT:
                distance = dec.decode_uint(models.split_offset) + 3
                split_free = dec.decode_uint(models.split_free)
                st.split(distance, split_free)
            else:
                from_top = dec.decode_uint(models.merge_index)
                offset_in = dec.decode_uint(models.merge_offset)
                first_free = dec.decode_uint(models.merge_free)
                st.merge(len(st.stack) - 1 - from_top, offset_in, first_free)
    if len(is_dummy) != vertex_total or len(faces) != 3 * face_total:
        raise _corrupt(
            f"connectivity decoded {len(is_dummy)} vertices and {len(faces) // 3} faces, "
            f"declared {vertex_total} and {face_total}"
        )
    if dec.consumed_size != len(data):
        raise _corrupt(f"connectivity stream has {len(data) - dec.consumed_size} unread bytes")
    return ConnectivityResult(None, np.asarray(is_dummy, bool), np.asarray(faces, np.int64).reshape(-1, 3))
