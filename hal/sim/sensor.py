"""The simulated LVDTs: exact bellows geometry, noise, electrical pickup, quantisation.

``LvdtArray.measure`` writes out the exact geometry of ``hal.model.lvdt`` for speed and
adds per channel seeded noise, mains pickup, an optional coil crosstalk and the rounding
to whole counts; a finger's LVDTs may be miswired, scaled and offset (``hal.sim.fingers``).
docs/design.md, *The simulated gripper* and *Wiring faults*.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

from hal.model.geometry import BELLOWS_ANGLES_RAD, N_COILS
from hal.model.params import FingerParams
from hal.sim.actuator import NOMINAL_BELLOWS, NOMINAL_SIGNS, ChannelTable, SignTable, seeded_rng
from hal.sim.plant import FingerPlant
from hal.types import N_FINGERS

#: Stream numbers of the seeded generators (``hal.sim.actuator.seeded_rng``).
DISTURBANCE_STREAM: Final = 1
NOISE_STREAM: Final = 2

#: Ticks of noise drawn at once (times 9 channels).
NOISE_BLOCK_TICKS: Final = 4096

N_CHANNELS: Final = N_FINGERS * N_COILS

#: 1.5 * 2^52: for |x| < 2^51, ``(x + _ROUNDER) - _ROUNDER`` is ``x`` rounded to the nearest
#: integer (ties to even, as ``round``), in two float additions instead of a call.
_ROUNDER: Final = 6755399441055744.0

# (sin beta_i, cos beta_i) of the bellows: m_i = (B^T p)_i = p1 sin beta_i - p2 cos beta_i.
_SIN_COS: Final = tuple((math.sin(b), math.cos(b)) for b in BELLOWS_ANGLES_RAD)


def bellows_from_tilt(
    lever_arm_m: float, joint_offset_m: float, p1: float, p2: float
) -> tuple[float, float, float]:
    """Exact finger-bellow displacements [m] (closed form of ``bellows_from_tilt_exact``)."""
    d, h = lever_arm_m, joint_offset_m
    k = 2.0 * d * d / (1.0 + math.sqrt(1.0 - p1 * p1 - p2 * p2))
    out = []
    for s, c in _SIN_COS:
        m = p1 * s - p2 * c
        n = m * (2.0 * h * d + k * m)  # L^2 - h^2, without cancellation
        out.append(n / (math.sqrt(h * h + n) + h))
    return (out[0], out[1], out[2])


class ElectricalPickup:
    """Mains pickup on each of the nine LVDT channels [m]: ``A g_i (sin(w t + a_i) +
    r sin(3 w t + b_i))`` with seeded phases ``a_i, b_i`` and gains ``g_i`` in [0.5, 1]."""

    __slots__ = ("_coef", "_omega", "amplitude_m")

    def __init__(
        self, amplitude_m: float, frequency_hz: float, harmonic_fraction: float, seed: int
    ) -> None:
        if amplitude_m < 0.0 or not frequency_hz > 0.0 or harmonic_fraction < 0.0:
            raise ValueError("pickup needs amplitude >= 0, frequency > 0, harmonic >= 0")
        rng = seeded_rng(seed, DISTURBANCE_STREAM)
        gains = rng.uniform(0.5, 1.0, N_CHANNELS)
        phases = rng.uniform(0.0, 2.0 * math.pi, (N_CHANNELS, 2))
        self.amplitude_m = amplitude_m
        self._omega = 2.0 * math.pi * frequency_hz
        coef = []
        for g, (a, b) in zip(gains.tolist(), phases.tolist(), strict=True):
            a1 = amplitude_m * float(g)
            a3 = a1 * harmonic_fraction
            # sin(x + a) = sin x cos a + cos x sin a
            coef.append((a1 * math.cos(a), a1 * math.sin(a), a3 * math.cos(b), a3 * math.sin(b)))
        self._coef = tuple(coef)

    def basis(self, t_s: float) -> tuple[float, float, float, float]:
        """``(sin wt, cos wt, sin 3wt, cos 3wt)`` at time ``t_s`` [s]."""
        x = self._omega * t_s
        s, c = math.sin(x), math.cos(x)
        return (s, c, s * (3.0 - 4.0 * s * s), c * (4.0 * c * c - 3.0))

    def value(self, channel: int, t_s: float) -> float:
        """The pickup [m] on ``channel`` (3 * finger + coil - 1) at ``t_s`` [s]."""
        s1, c1, s3, c3 = self.basis(t_s)
        k1, k2, k3, k4 = self._coef[channel]
        return k1 * s1 + k2 * c1 + k3 * s3 + k4 * c3

    @property
    def coefficients(self) -> tuple[tuple[float, float, float, float], ...]:
        """Per channel, the weights [m] of ``basis``."""
        return self._coef


class GaussianBlock:
    """Seeded standard-normal floats, drawn ``NOISE_BLOCK_TICKS`` ticks at a time."""

    __slots__ = ("_block", "_i", "_rng", "_width")

    def __init__(self, seed: int, width: int) -> None:
        self._rng = seeded_rng(seed, NOISE_STREAM)
        self._width = width
        self._block: list[float] = []
        self._i = 0

    def take(self) -> int:
        """Reserve ``width`` numbers; returns the index of the first in ``block``."""
        i = self._i
        if i + self._width > len(self._block):
            self._block = self._rng.standard_normal(self._width * NOISE_BLOCK_TICKS).tolist()
            i = 0
        self._i = i + self._width
        return i

    @property
    def block(self) -> list[float]:
        return self._block


#: Per finger, per physical LVDT channel: a gain factor, or an offset [m].
ChannelValues = tuple[tuple[float, float, float], ...]
NOMINAL_GAINS: Final[ChannelValues] = ((1.0, 1.0, 1.0),) * N_FINGERS
NOMINAL_OFFSETS: Final[ChannelValues] = ((0.0, 0.0, 0.0),) * N_FINGERS


class LvdtArray:
    """The nine LVDTs of the gripper: fills ``Measurement.lvdt_m`` from the plants' states.

    Wiring (per finger, per physical channel j; the defaults: as built): ``bellows[f][j]``,
    the bellow (1..3) channel j measures, ``signs[f][j]`` (+1, or -1 reversed), ``gains``
    and ``offsets_m``: reading j = sign x gain x (bellow's displacement + its noise, pickup
    and crosstalk) + offset, then rounded to whole counts (``quantize``).
    """

    __slots__ = (
        "_area_ratio",
        "_count_m",
        "_counts_per_m",
        "_crosstalk",
        "_d",
        "_extra",
        "_h",
        "_noise",
        "_noise_m",
        "_offset_m",
        "_pickup",
        "_raw",
        "_scale",
        "_source",
        "_wired",
        "quantize",
    )

    def __init__(
        self,
        params: FingerParams,
        *,
        seed: int = 0,
        noise_m: float = 0.0,
        quantize: bool = True,
        pickup: ElectricalPickup | None = None,
        crosstalk_m_per_n: float = 0.0,
        bellows: ChannelTable = NOMINAL_BELLOWS,
        signs: SignTable = NOMINAL_SIGNS,
        gains: ChannelValues = NOMINAL_GAINS,
        offsets_m: ChannelValues = NOMINAL_OFFSETS,
    ) -> None:
        if noise_m < 0.0:
            raise ValueError(f"LVDT noise must be >= 0 m, got {noise_m}")
        if len(bellows) != N_FINGERS or any(sorted(b) != [1, 2, 3] for b in bellows):
            raise ValueError(f"each finger's LVDT bellows must be a permutation of 1..3: {bellows}")
        tables = (signs, gains, offsets_m)
        if any(len(t) != N_FINGERS or any(len(row) != N_COILS for row in t) for t in tables):
            raise ValueError("LVDT signs, gains and offsets must be 3 x 3")
        if not all(x in (-1.0, 1.0) for row in signs for x in row):
            raise ValueError(f"LVDT signs must be +1 or -1, got {signs}")
        if not all(math.isfinite(x) for t in (gains, offsets_m) for row in t for x in row):
            raise ValueError("LVDT gains and offsets must be finite")
        self._d = params.lever_arm_m
        self._h = params.joint_offset_m
        self._area_ratio = params.area_ratio
        self._counts_per_m = params.lvdt_counts_per_m
        self._count_m = 1.0 / params.lvdt_counts_per_m
        self._noise_m = noise_m
        self._noise = GaussianBlock(seed, N_CHANNELS) if noise_m > 0.0 else None
        self._pickup = pickup if pickup is not None and pickup.amplitude_m > 0.0 else None
        self._crosstalk = crosstalk_m_per_n
        self._extra = [0.0] * N_CHANNELS  # noise + pickup + crosstalk of this sample [m]
        self.quantize = quantize
        # Miswired: per physical channel 3 f + j, the bellow channel it reads (3 f + b - 1),
        # sign x gain and offset [m]; ``_raw`` holds the bellows' unrounded readings.
        self._source = [N_COILS * f + b - 1 for f in range(N_FINGERS) for b in bellows[f]]
        self._scale = [float(s * g) for sr, gr in zip(signs, gains, strict=True)
                       for s, g in zip(sr, gr, strict=True)]  # fmt: skip
        self._offset_m = [float(x) for row in offsets_m for x in row]
        self._raw = [0.0] * N_CHANNELS
        self._wired = not (
            self._source == list(range(N_CHANNELS))
            and all(x == 1.0 for x in self._scale)
            and all(x == 0.0 for x in self._offset_m)
        )

    @property
    def count_m(self) -> float:
        """One LVDT count [m]: the quantisation step."""
        return self._count_m

    def measure(self, plants: Sequence[FingerPlant], t_s: float, out: list[float]) -> None:
        """Fill ``out[3 f + i]`` with LVDT ``i`` of finger ``f`` [m] at time ``t_s`` [s]."""
        extra = self._extra
        if self._noise is not None or self._pickup is not None or self._crosstalk:
            self._disturb(plants, t_s, extra)
        d, h = self._d, self._h
        two_hd, hh, two_dd = 2.0 * h * d, h * h, 2.0 * d * d
        (s1, c1), (s2, c2), (s3, c3) = _SIN_COS
        sqrt = math.sqrt
        if self.quantize:  # work in counts; (x + R) - R rounds x to the nearest whole count
            unit, rounder, step = self._counts_per_m, _ROUNDER, self._count_m
        else:
            unit, rounder, step = 1.0, 0.0, 1.0
        wired = self._wired
        if wired:  # the bellows' readings unrounded, in counts, into _raw; the channels below
            dest, r, q = self._raw, 0.0, 1.0
        else:
            dest, r, q = out, rounder, step
        gain = self._area_ratio * unit
        base = 0
        for plant in plants:
            p1, p2 = plant.p1, plant.p2
            k = two_dd / (1.0 + sqrt(1.0 - p1 * p1 - p2 * p2))
            m = p1 * s1 - p2 * c1
            n = m * (two_hd + k * m)  # L^2 - h^2, without cancellation
            x = gain * n / (sqrt(hh + n) + h) + unit * extra[base]
            dest[base] = (x + r - r) * q
            m = p1 * s2 - p2 * c2
            n = m * (two_hd + k * m)
            x = gain * n / (sqrt(hh + n) + h) + unit * extra[base + 1]
            dest[base + 1] = (x + r - r) * q
            m = p1 * s3 - p2 * c3
            n = m * (two_hd + k * m)
            x = gain * n / (sqrt(hh + n) + h) + unit * extra[base + 2]
            dest[base + 2] = (x + r - r) * q
            base += 3
        if wired:
            raw, source, scale, offset = self._raw, self._source, self._scale, self._offset_m
            for i in range(N_CHANNELS):
                x = scale[i] * raw[source[i]] + unit * offset[i]
                out[i] = (x + rounder - rounder) * step

    def _disturb(self, plants: Sequence[FingerPlant], t_s: float, extra: list[float]) -> None:
        """Noise, pickup and crosstalk [m] of this sample, per channel, into ``extra``."""
        if self._noise is not None:
            j = self._noise.take()
            block, rms = self._noise.block, self._noise_m
            for i in range(N_CHANNELS):
                extra[i] = rms * block[j + i]
        else:
            extra[:] = [0.0] * N_CHANNELS
        if self._pickup is not None:
            b1, b2, b3, b4 = self._pickup.basis(t_s)
            for i, (k1, k2, k3, k4) in enumerate(self._pickup.coefficients):
                extra[i] += k1 * b1 + k2 * b2 + k3 * b3 + k4 * b4
        k = self._crosstalk
        if k:
            base = 0
            for plant in plants:
                extra[base] += k * plant.f1
                extra[base + 1] += k * plant.f2
                extra[base + 2] += k * plant.f3
                base += 3
