"""Configuration of the velocity estimators and of the LVDT input filter.

The differentiated coordinates are the tilt-vector components ``p1, p2`` (dimensionless,
``|p| < 0.5``), sampled at 1-5 kHz (2 kHz by default).  One coil fires every tick, so
``pddot`` switches between about +-600 and +-900 1/s^2 from one tick to the next; the
design bound is ``H = 1000 1/s^2`` and the defaults keep a 30 % margin over it.  LVDT
noise is 1e-5..1e-4 rms in ``p``.

The defaults were tuned on such signals: two sines, bang-bang ``t^2`` pieces with
``|y''|`` up to 1000 1/s^2, and a coil-like ``y''`` of +-600..900 1/s^2 switched every
tick, each without noise and with 1e-5 and 1e-4 rms noise, at 1, 2 and 5 kHz.  The
figures quoted below are mean RMS rate errors [1/s] over the three signals after a 0.1 s
transient, "quiet / 1e-4 noise", at 2 kHz unless said otherwise; they come from
``python -m bench.bench_differentiators --sweep``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from hal.keys import param, section

EstimatorKind = Literal["sosm", "levant", "filtered_difference"]


@dataclass(frozen=True, slots=True)
class SosmConfig:
    """Sub-optimal second-order sliding-mode differentiator (Eq. 15-17).

    Convergence (Bartolini-Ferrara-Usai, with their ``alpha* = 1/gain_ratio`` and
    ``U_M = gain_ratio * vm``) is guaranteed for every signal with ``|y''| <= H`` when

        vm > H   and   gain_ratio * vm > 4 H / (3 - 1 / gain_ratio);

    ``guaranteed_bound()`` is the largest such ``H``.  For ``gain_ratio >= 5/3`` the second
    condition follows from the first; below, it is the binding one.  Sampled, the rate
    error settles in a band of order ``gain_ratio * vm * T / substeps``.

    Defaults ``vm = 1500``, ``gain_ratio = 1.5``: guaranteed up to ``H = 1312.5 1/s^2``.
    The error grows with both gains (1500/1.5: 0.267 / 0.438; 1500/2: 0.320 / 0.483;
    1500/3: 0.429 / 0.593; 2000/1.5: 0.334 / 0.524), so they are the smallest that keep the
    30 % margin; a smaller ``vm`` (1200/1.5: 0.245 / 0.403, guaranteed only to 1050)
    re-converges more slowly after each jump of ``y''`` (worst max error 3.5 against 2.7).

    ``substeps``: the observer makes that many exact steps per sample against the
    measurement interpolated linearly between samples, so the relay switches between
    samples.  Mean RMS for 1, 2, 4, 8 sub-steps: 1.104, 0.543, 0.267, 0.190 quiet and
    1.119, 0.614, 0.438, 0.391 with noise, for about 0.7, 0.8, 1.2, 1.8 us per update
    (CPython 3.11 on the development machine): 4 is the knee.
    """

    vm: float = param(
        1500.0,
        doc="V_M of Eq. 17: the smaller observer gain, must exceed the bound H on |y''|",
        unit="1/s^2",
        gt=0,
        le=1e7,
    )
    gain_ratio: float = param(
        1.5,
        doc="alpha of Eq. 17 (not the finger angle): the braking gain is gain_ratio * vm",
        unit="",
        gt=1,
        le=100,
    )
    substeps: int = param(
        4,
        doc="Observer sub-steps per sample, on the linearly interpolated measurement",
        unit="",
        ge=1,
        le=64,
    )

    def guaranteed_bound(self) -> float:
        """Largest ``H`` [1/s^2] meeting both conditions: ``min(vm, vm (3 r - 1) / 4)``."""
        r = self.gain_ratio
        return min(self.vm, self.vm * (3.0 * r - 1.0) / 4.0)


@dataclass(frozen=True, slots=True)
class LevantConfig:
    """Levant's robust exact first-order differentiator (Levant 2003), a baseline.

    ``lipschitz`` is the bound ``L`` on ``|y''|``: the differentiator is exact for every
    signal with ``|y''| <= L``; sampled with period ``T`` its accuracy is
    ``|z1 - y'| <= mu L T``, and ``O(sqrt(L eps))`` with noise ``eps``.  The error grows
    linearly with ``L`` (1000: 0.477 / 0.594; 1300: 0.611 / 0.675; 2000: 0.943 / 0.952),
    but below the signal's ``|y''|`` the signal is lost: ``L = 800`` is worse, not better
    (0.890 / 0.916, worst max error 6.4 against 4.2), on the 1000 1/s^2 pieces.  The
    default ``L = 1300`` keeps the SOSM default's 30 % margin.  ``lambda1 = 1.5`` and
    ``lambda0 = 1.1`` are Levant's gains.
    """

    lipschitz: float = param(
        1300.0,
        doc="L: bound on the second derivative |y''| of the differentiated signal",
        unit="1/s^2",
        gt=0,
        le=1e7,
    )
    lambda1: float = param(
        1.5, doc="Gain of the square-root term (Levant 2003: 1.5)", unit="", gt=0, le=100
    )
    lambda0: float = param(
        1.1, doc="Gain of the discontinuous term (Levant 2003: 1.1)", unit="", gt=0, le=100
    )


@dataclass(frozen=True, slots=True)
class FilteredDifferenceConfig:
    """Backward difference through a first-order low-pass, a baseline.

    The error is a lag, at most ``|y''| T (1/2 + (1 - a) / a)`` with
    ``a = 1 - exp(-2 pi fc T)``, plus the difference's noise ``sqrt(2) eps / T`` reduced by
    ``sqrt(a / (2 - a))``.  Quiet, a higher cut-off is always better; with 1e-4 noise the
    optimum is 500-600 Hz at 2 kHz and 300-400 Hz at 5 kHz.  The default 400 Hz is within
    10 % of the best in every case swept (2 kHz: 300 Hz 0.295 / 0.331, 400 Hz
    0.246 / 0.306, 500 Hz 0.219 / 0.300; 5 kHz with noise: 0.311, 0.304, 0.320; worst
    max error 1.06, 1.13, 1.22).
    """

    cutoff_hz: float = param(
        400.0,
        doc="Cut-off frequency of the low-pass on the backward difference",
        unit="Hz",
        gt=0,
        le=1e5,
    )


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """The velocity estimator, one per differentiated coordinate, and its parameters.

    (``section()`` returns a ``dataclasses.field``; ruff's RUF009 cannot know it.)
    """

    kind: Literal["sosm", "levant", "filtered_difference"] = param(
        "sosm",
        doc="Estimator: sosm (Eq. 15-17), levant or filtered_difference",
        unit="",
    )
    polar_phi_scale: float = param(
        6.0,
        doc="Polar coordinates only: the phi differentiator's gain (vm, lipschitz) is this "
        "many times the alpha one, since |phi''| ~ |pddot| / sin(alpha) (6: alpha >= 10 deg)",
        unit="",
        ge=1,
        le=100,
    )
    sosm: SosmConfig = section(
        SosmConfig, doc="Sub-optimal second-order sliding-mode differentiator (Eq. 15-17)"
    )
    levant: LevantConfig = section(
        LevantConfig, doc="Levant's robust exact differentiator (baseline)"
    )
    filtered_difference: FilteredDifferenceConfig = section(
        FilteredDifferenceConfig, doc="Low-pass filtered backward difference (baseline)"
    )


@dataclass(frozen=True, slots=True)
class InputFilterConfig:
    """First-order low-pass on the LVDT signals (the paper's Fig. 7 filter).

    Off by default: against white LVDT noise of 1e-5..1e-4 it buys the default SOSM
    nothing (mean RMS over 1-5 kHz: off 0.306 / 0.458, 500 Hz 0.328 / 0.437, 200 Hz
    0.417 / 0.466) and it delays the position by ``1 / (2 pi fc)``, lag the sliding loop
    has to absorb.  Enable it against electrical disturbances above the cut-off; the
    default 500 Hz delays by 0.32 ms, less than a 2 kHz tick.
    """

    enabled: bool = param(False, doc="Filter the LVDT signals before differentiation", unit="")
    cutoff_hz: float = param(
        500.0,
        doc="Cut-off frequency of the first-order input filter",
        unit="Hz",
        gt=0,
        le=1e5,
    )


def scaled_for_phi(cfg: EstimatorConfig) -> EstimatorConfig:
    """The estimator of phi in polar coordinates: gains bounding ``|phi''|`` instead of ``|p''|``.

    ``phi'' = (pddot . n_perp) / sin(alpha) + ...``, so a bound ``H`` on the tilt's second
    derivative becomes ``H / sin(alpha)`` on phi's; ``polar_phi_scale`` picks the smallest
    alpha covered.  The filtered difference has no such bound and is unchanged.
    """
    k = cfg.polar_phi_scale
    return dataclasses.replace(
        cfg,
        sosm=dataclasses.replace(cfg.sosm, vm=cfg.sosm.vm * k),
        levant=dataclasses.replace(cfg.levant, lipschitz=cfg.levant.lipschitz * k),
    )
