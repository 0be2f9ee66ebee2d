"""Configuration of the velocity estimators and of the LVDT input filter.

The defaults are sized for the tilt coordinates' second derivative (docs/design.md,
*Velocities*) and were tuned with ``python -m bench.bench_differentiators --sweep``, whose
figures are in docs/benchmarks.md, *Figures behind the defaults and the hot path*.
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

    Defaults ``vm = 1500``, ``gain_ratio = 1.5``: guaranteed up to ``H = 1312.5 1/s^2``,
    30 % over the tilt coordinates' ``|pddot| <= 1000 1/s^2``.  The error grows with both
    gains, so they are the smallest that keep that margin; a smaller ``vm`` re-converges
    more slowly after each jump of ``y''``.

    ``substeps``: the observer makes that many exact steps per sample against the
    measurement interpolated linearly between samples, so the relay switches between
    samples; 4 is the knee of accuracy against cost.  The sweep's figures:
    docs/benchmarks.md.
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
    linearly with ``L``, but below the signal's ``|y''|`` the signal is lost, so a smaller
    ``L`` is worse, not better; the default ``L = 1300`` keeps the SOSM default's 30 %
    margin (docs/benchmarks.md).  ``lambda1 = 1.5`` and ``lambda0 = 1.1`` are Levant's gains.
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
    ``sqrt(a / (2 - a))``.  Quiet, a higher cut-off is always better; with noise the
    optimum depends on the rate, and the default 400 Hz is within 10 % of the best in every
    case swept (docs/benchmarks.md).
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
    nothing (docs/benchmarks.md) and it delays the position by ``1 / (2 pi fc)``, lag the
    sliding loop has to absorb.  Enable it against electrical disturbances above the cut-off; the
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
