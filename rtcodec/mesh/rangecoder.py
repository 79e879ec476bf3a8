"""A small adaptive multi-symbol range coder (32-bit, byte-oriented, carry-propagating).

Encoder state: ``low`` (an integer that may carry past 2**32) and ``range`` (2**24 <= range
< 2**32 after normalisation). Coding a symbol with cumulative frequency ``cum``, frequency ``freq``
out of ``total`` (total <= 2**16)::

    r = range // total;  low += r * cum;  range = r * freq
    while range < 2**24: emit the top byte of low (bits 24..31); low = (low << 8) mod 2**32; range <<= 8

A carry out of bit 32 increments the bytes already emitted (0xFF bytes roll over to 0x00).
``finish()`` emits the 4 bytes of ``low``, most significant first. The decoder keeps
``code = value - low`` and mirrors each step; a valid stream never has ``code // r >= total``
and never reads past its last byte, so both are reported as errors.

:class:`AdaptiveModel` is the frequency table both sides update identically: every coded symbol
adds ``FREQ_INCREMENT`` to its count; when the total exceeds ``FREQ_LIMIT`` every count is halved
(rounding up, so no count reaches zero).
"""

from __future__ import annotations

from rtcodec.errors import CorruptDataError, InvalidArgumentError, TruncatedError, describe

__all__ = [
    "FREQ_INCREMENT",
    "FREQ_LIMIT",
    "AdaptiveModel",
    "RangeDecoder",
    "RangeEncoder",
    "small_uint_model",
    "uint_model",
]

_TOP = 1 << 24
_MASK32 = 0xFFFFFFFF
FREQ_INCREMENT = 24
FREQ_LIMIT = 1 << 16
_RAW_CHUNK_BITS = 16
# Bit lengths 0..64 of an unsigned 64-bit integer.
_INT_BUCKETS = 65


class AdaptiveModel:
    """Adaptive frequencies of ``symbol_count`` symbols, all starting at 1 (or ``frequencies``).

    No cumulative table is kept: coded symbols are mostly the first few of a model, so summing
    the frequencies below one as it is coded costs less than rebuilding a table after each
    update."""

    __slots__ = ("freq", "total")

    def __init__(self, symbol_count: int, frequencies: list[int] | None = None) -> None:
        self.freq = [1] * symbol_count if frequencies is None else list(frequencies)
        if len(self.freq) != symbol_count or min(self.freq, default=1) < 1:
            raise InvalidArgumentError(
                describe("model frequencies", expected=f"{symbol_count} values >= 1", found=self.freq[:8])
            )
        self.total = sum(self.freq)

    def update(self, symbol: int) -> None:
        freq = self.freq
        freq[symbol] += FREQ_INCREMENT
        self.total += FREQ_INCREMENT
        if self.total > FREQ_LIMIT:
            self.freq = freq = [(f + 1) >> 1 for f in freq]
            self.total = sum(freq)


class RangeEncoder:
    """Collects coded symbols into bytes; call :meth:`finish` once at the end."""

    __slots__ = ("low", "out", "range")

    def __init__(self) -> None:
        self.low = 0
        self.range = _MASK32
        self.out = bytearray()

    def _encode(self, cum: int, freq: int, total: int) -> None:
        r = self.range // total
        low = self.low + r * cum
        rng = r * freq
        if low > _MASK32:
            self._carry()
            low &= _MASK32
        out = self.out
        while rng < _TOP:
            out.append(low >> 24)
            low = (low << 8) & _MASK32
            rng <<= 8
        self.low = low
        self.range = rng

    def _carry(self) -> None:
        out = self.out
        i = len(out) - 1
        while out[i] == 0xFF:
            out[i] = 0
            i -= 1
        out[i] += 1

    def encode(self, model: AdaptiveModel, symbol: int) -> None:
        """Code ``symbol`` with ``model`` and update the model."""
        freq = model.freq
        self._encode(sum(freq[:symbol]), freq[symbol], model.total)
        model.update(symbol)

    def encode_bits(self, value: int, bit_count: int) -> None:
        """Code the low ``bit_count`` bits of ``value`` as equiprobable, most significant chunk first."""
        while bit_count > 0:
            take = min(bit_count, _RAW_CHUNK_BITS)
            bit_count -= take
            self._encode((value >> bit_count) & ((1 << take) - 1), 1, 1 << take)

    def encode_uint(self, bucket_model: AdaptiveModel, value: int) -> None:
        """Code ``value >= 0``: its bit length with ``bucket_model`` (65 symbols), then the bits below the top one."""
        k = value.bit_length()
        self.encode(bucket_model, k)
        if k > 1:
            self.encode_bits(value, k - 1)

    def encode_small_uint(self, model: AdaptiveModel, value: int) -> None:
        """Code ``value >= 0`` with ``model`` (from :func:`small_uint_model`): values below
        ``SMALL_DIRECT`` are symbols; larger ones are symbol ``SMALL_DIRECT + k - SMALL_K0`` (k = bit
        length) followed by the k - 1 bits below the top one."""
        if value < SMALL_DIRECT:
            self.encode(model, value)
        else:
            k = value.bit_length()
            self.encode(model, SMALL_DIRECT + k - SMALL_K0)
            self.encode_bits(value, k - 1)

    def finish(self) -> bytes:
        low = self.low
        self.out += bytes(((low >> 24) & 0xFF, (low >> 16) & 0xFF, (low >> 8) & 0xFF, low & 0xFF))
        return bytes(self.out)


SMALL_DIRECT = 16
SMALL_K0 = SMALL_DIRECT.bit_length()  # bit length of the smallest escaped value
_SMALL_SYMBOLS = SMALL_DIRECT + 64 - SMALL_K0 + 1


def small_uint_model(starting: tuple[int, ...] = ()) -> AdaptiveModel:
    """A fresh model for :meth:`RangeEncoder.encode_small_uint` / :meth:`RangeDecoder.decode_small_uint`;
    ``starting`` gives the starting frequencies of its first symbols (the others start at 1)."""
    return AdaptiveModel(_SMALL_SYMBOLS, [*starting, *[1] * max(0, _SMALL_SYMBOLS - len(starting))])


def uint_model() -> AdaptiveModel:
    """A fresh bucket model for :meth:`RangeEncoder.encode_uint` / :meth:`RangeDecoder.decode_uint`."""
    return AdaptiveModel(_INT_BUCKETS)


class RangeDecoder:
    """Decodes what :class:`RangeEncoder` wrote; ``field`` and ``offset`` name the stream in errors."""

    __slots__ = ("code", "data", "field", "offset", "pos", "range")

    def __init__(self, data: bytes, *, field: str, offset: int) -> None:
        self.field = field
        self.offset = offset
        if len(data) < 4:
            raise TruncatedError(
                describe(
                    "range-coded stream", expected=">= 4 bytes", found=f"{len(data)} bytes", field=field, offset=offset
                )
            )
        self.data = data
        self.pos = 4
        self.code = int.from_bytes(data[:4], "big")
        self.range = _MASK32

    def _fail_value(self) -> CorruptDataError:
        return CorruptDataError(
            describe("range coder value outside the coded interval", field=self.field, offset=self.offset + self.pos)
        )

    def _normalise(self, code: int, rng: int) -> None:
        data = self.data
        pos = self.pos
        while rng < _TOP:
            if pos >= len(data):
                raise TruncatedError(
                    describe(
                        "range-coded stream ended early",
                        expected="more bytes",
                        found=f"{len(data)} bytes",
                        field=self.field,
                        offset=self.offset + pos,
                    )
                )
            code = (code << 8) | data[pos]
            pos += 1
            rng <<= 8
        self.pos = pos
        self.code = code
        self.range = rng

    def decode(self, model: AdaptiveModel) -> int:
        """Decode one symbol with ``model`` and update the model."""
        total = model.total
        r = self.range // total
        code = self.code
        v = code // r
        if v >= total:
            raise self._fail_value()
        freq = model.freq
        symbol = 0
        low = 0
        f = freq[0]
        while low + f <= v:  # v < total, so this stops at the last symbol at the latest
            low += f
            symbol += 1
            f = freq[symbol]
        # _normalise and AdaptiveModel.update inlined: this is the decoders' innermost call
        code -= r * low
        r *= f
        if r < _TOP:
            self._normalise(code, r)
        else:
            self.code = code
            self.range = r
        freq[symbol] = f + FREQ_INCREMENT
        total += FREQ_INCREMENT
        if total > FREQ_LIMIT:
            model.freq = freq = [(x + 1) >> 1 for x in freq]
            total = sum(freq)
        model.total = total
        return symbol

    def decode_bits(self, bit_count: int) -> int:
        value = 0
        while bit_count > 0:
            take = min(bit_count, _RAW_CHUNK_BITS)
            bit_count -= take
            r = self.range >> take
            code = self.code
            v = code // r
            if v >> take:
                raise self._fail_value()
            self._normalise(code - r * v, r)
            value = (value << take) | v
        return value

    def decode_uint(self, bucket_model: AdaptiveModel) -> int:
        k = self.decode(bucket_model)
        if k <= 1:
            return k
        return (1 << (k - 1)) | self.decode_bits(k - 1)

    def decode_small_uint(self, model: AdaptiveModel) -> int:
        s = self.decode(model)
        if s < SMALL_DIRECT:
            return s
        k = s - SMALL_DIRECT + SMALL_K0
        return (1 << (k - 1)) | self.decode_bits(k - 1)

    @property
    def consumed_size(self) -> int:
        """Bytes read so far (a complete valid stream reads exactly all of its bytes)."""
        return self.pos
