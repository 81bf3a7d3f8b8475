"""Deterministic faults on the emulated serial line: bit flips, dropped bytes, duplicated bytes
(docs/emulator.md, "Line faults": the parameters, and why the draws depend only on the seed and the order of
the bytes). The emu:// handler (protocol_emu.py) applies ``to_board`` to what the host writes and ``read``
to what the board sent, before the host reads it.
"""

from __future__ import annotations

import enum
import random
from dataclasses import asdict, dataclass, field


class Direction(enum.Enum):
    BOTH = "both"
    TO_BOARD = "to-board"   # host -> robot (RXD)
    TO_HOST = "to-host"     # robot -> host (TXD)


# emu:// query parameters of the noise (docs/emulator.md)
RATE_PARAMETERS = ("flip", "drop", "dup")
# noise=RATE: a byte-error rate, split in equal thirds (NoiseSettings.byte_error_rate); flip/drop/dup given
# with it override their third.
PARAMETERS = ("noise", *RATE_PARAMETERS, "noise_seed", "noise_dir")


class LineNoiseError(ValueError):
    """Bad noise settings (one line naming the parameter)."""


@dataclass
class FaultCounts:
    bytes: int = 0
    flipped: int = 0
    dropped: int = 0
    duplicated: int = 0


@dataclass(frozen=True)
class NoiseSettings:
    flip: float = 0.0   # probability that a byte gets one bit flipped
    drop: float = 0.0   # ... is lost
    dup: float = 0.0    # ... arrives twice
    seed: int = 0
    direction: Direction = Direction.BOTH

    def __post_init__(self):
        for name in RATE_PARAMETERS:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0.0 <= v <= 1.0):   # also rejects NaN
                raise LineNoiseError(f"noise rate {name}={v!r} is not a probability in [0, 1]")
        if self.flip + self.drop + self.dup > 1.0:
            raise LineNoiseError(f"noise rates flip+drop+dup = {self.flip + self.drop + self.dup:g} exceed 1")
        if not 0 <= self.seed < 2**63:
            raise LineNoiseError(f"noise_seed={self.seed} is outside 0..2^63-1")

    @classmethod
    def byte_error_rate(cls, rate: float, seed: int = 0) -> NoiseSettings:
        """A line on which a fraction ``rate`` of the bytes, in both directions, is hit: one third flipped,
        one third dropped, one third duplicated."""
        if not (isinstance(rate, int | float) and 0.0 <= rate <= 1.0):
            raise LineNoiseError(f"line noise rate {rate!r} is not a probability in [0, 1]")
        return cls(rate / 3, rate / 3, rate / 3, seed, Direction.BOTH)

    @property
    def active(self) -> bool:
        return self.flip + self.drop + self.dup > 0.0

    def url_query(self) -> str:
        """The emu:// query parameters that select these settings ('' when there is no noise)."""
        if not self.active:
            return ""
        return (f"&flip={self.flip!r}&drop={self.drop!r}&dup={self.dup!r}&noise_seed={self.seed}"
                f"&noise_dir={self.direction.value}")

    @classmethod
    def from_query(cls, values: dict[str, str]) -> NoiseSettings:
        """From emu:// query values (name -> text); a malformed value raises LineNoiseError naming it."""
        def value(name: str, convert, problem: str, label: str = ""):
            try:
                return convert(values[name])
            except ValueError:
                raise LineNoiseError(f"{label}{name}={values[name]!r} {problem}") from None

        kw: dict = {}
        if "noise" in values:
            base = cls.byte_error_rate(value("noise", float, "is not a number"))
            kw.update(flip=base.flip, drop=base.drop, dup=base.dup)
        for name in RATE_PARAMETERS:
            if name in values:
                kw[name] = value(name, float, "is not a number", "noise rate ")
        if "noise_seed" in values:
            kw["seed"] = value("noise_seed", lambda t: int(t, 0), "is not an integer")
        if "noise_dir" in values:
            kw["direction"] = value("noise_dir", Direction,
                                    f"is not one of {', '.join(d.value for d in Direction)}")
        return cls(**kw)


class _Channel:
    """One direction of the line: its own generator and counts."""

    def __init__(self, settings: NoiseSettings, stream: int, enabled: bool):
        self.enabled = enabled
        self.flip = settings.flip
        self.drop = self.flip + settings.drop
        self.dup = self.drop + settings.dup
        self.rng = random.Random(settings.seed * 2 + stream)
        self.counts = FaultCounts()

    def apply(self, data: bytes) -> bytes:
        if not self.enabled or not data:
            return data
        out = bytearray()
        rng, c = self.rng, self.counts
        for b in data:
            c.bytes += 1
            r = rng.random()
            if r >= self.dup:
                out.append(b)
            elif r < self.flip:
                out.append(b ^ (1 << rng.randrange(8)))
                c.flipped += 1
            elif r < self.drop:
                c.dropped += 1
            else:
                out += bytes((b, b))
                c.duplicated += 1
        return bytes(out)


@dataclass
class LineNoise:
    """The faults of one emulated line (both directions) and the host-side bytes the noise has produced
    but the host has not read yet (a duplicated byte can make more arrive than were asked for)."""

    settings: NoiseSettings
    _to_board: _Channel = field(init=False)
    _to_host: _Channel = field(init=False)
    _unread: bytearray = field(init=False, default_factory=bytearray)

    def __post_init__(self):
        d = self.settings.direction
        self._to_board = _Channel(self.settings, 0, d in (Direction.BOTH, Direction.TO_BOARD))
        self._to_host = _Channel(self.settings, 1, d in (Direction.BOTH, Direction.TO_HOST))

    def to_board(self, data: bytes) -> bytes:
        return self._to_board.apply(data)

    def read(self, read_clean, size: int) -> bytes:
        """read(size) of the host: the board's bytes (from ``read_clean(n)``) after the noise."""
        if len(self._unread) < size:
            self._unread += self._to_host.apply(read_clean(size - len(self._unread)))
        out = bytes(self._unread[:size])
        del self._unread[:size]
        return out

    @property
    def unread(self) -> int:
        return len(self._unread)

    def discard_unread(self) -> None:
        self._unread.clear()

    @property
    def counts(self) -> dict[str, dict[str, int]]:
        return {"to_board": asdict(self._to_board.counts), "to_host": asdict(self._to_host.counts)}
