"""Per-finger bounded least squares of the plant figures, and the dead-time search.

For one dead time (whole ticks) each finger's stiffness, damping, excited coils' gains
and lag are fitted by ``scipy.optimize.least_squares`` (trust-region reflective, within
bounds) to the three LVDTs in counts; the 1-sigma figures come from its Jacobian at the
optimum, scaled by the residual's variance.  The dead time is the one of least total
chi-square over the fingers, searched downhill from the configured one, each new dead
time warm-started from its neighbour.  Method and caveats: docs/identify.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from gripperd.calibration.recording import FingerRecord
from gripperd.errors import EXIT_FAILURE, GripperdError
from gripperd.identify.model import Array, FingerModel, PlantFigures, tilt_from_lvdt
from hal.model.params import FingerParams

#: Names of the fitted figures, in the order of the parameter vector.
NAMES: Final = (
    "bending_stiffness_nm_per_rad",
    "damping_nms_per_rad",
    "coil_gain_1",
    "coil_gain_2",
    "coil_gain_3",
    "actuator_lag_s",
)
UNITS: Final = ("N m/rad", "N m s/rad", "", "", "", "s")
#: Scale of a figure whose configured value is 0 (the fit works in units of the scale).
_FLOOR_SCALE: Final = (0.01, 1e-3, 1.0, 1.0, 1.0, 1e-3)
#: Bounds of each figure, in units of its scale (the configured value).
_LOWER: Final = (0.0, 0.0, 0.02, 0.02, 0.02, 0.0)
_UPPER: Final = (50.0, 50.0, 5.0, 5.0, 5.0, 50.0)

MIN_REST_TICKS: Final = 10
"""Ticks at rest (before the first coil) needed to measure the LVDTs' zero."""
MAX_RELATIVE_SIGMA: Final = 0.05
"""A figure whose 1-sigma exceeds this share of its value is flagged poorly identified."""
MAX_RESIDUAL_RATIO: Final = 2.0
"""A residual above this many times the LVDT noise: the model does not explain the data."""
MIN_DEAD_TIME_CHI2: Final = 25.0
"""The runner-up dead time must be worse by this much chi-square for the choice to hold."""
QUANTISATION_RMS_COUNTS: Final = 1.0 / math.sqrt(12.0)
"""The RMS of rounding to whole counts: the floor of the noise figure."""


class IdentifyError(GripperdError):
    """Identification cannot be done with this recording (exit status 1)."""

    exit_code: int = EXIT_FAILURE


def scipy_least_squares() -> Callable[..., Any]:
    """``scipy.optimize.least_squares``, or ``IdentifyError`` saying how to install it."""
    try:
        from scipy.optimize import least_squares  # noqa: PLC0415 - the identify extra
    except ImportError:
        raise IdentifyError(
            "gripperd identify needs scipy: pip install 'gripperd[identify]' "
            "(or pip install 'scipy>=1.11')"
        ) from None
    fn: Callable[..., Any] = least_squares
    return fn


@dataclass(frozen=True)
class Nominal:
    """The configured figures: the fit's start, scale and reference."""

    bending_stiffness_nm_per_rad: float
    damping_nms_per_rad: float
    actuator_lag_s: float
    dead_time_ticks: int

    def vector(self) -> tuple[float, ...]:
        return (
            self.bending_stiffness_nm_per_rad,
            self.damping_nms_per_rad,
            1.0,
            1.0,
            1.0,
            self.actuator_lag_s,
        )


@dataclass(frozen=True)
class Estimate:
    """One figure: its value and 1-sigma, the configured value, whether it was fitted."""

    name: str
    value: float
    sigma: float
    configured: float
    unit: str
    fitted: bool = True

    @property
    def relative_sigma(self) -> float:
        return self.sigma / abs(self.value) if self.value else math.inf


@dataclass
class FingerFit:
    """One finger's fit at one dead time."""

    finger: int
    dead_time_ticks: int
    x: NDArray[np.float64]  # the figures in units of their scale (all six)
    estimates: list[Estimate]
    residual_counts: float  # RMS over the three LVDTs
    residual_deg: float  # RMS of the tilt's difference
    chi2: float  # sum of squared residuals over the noise variance
    evaluations: int  # of the model
    iterations: int  # Jacobians computed

    def figures(self) -> PlantFigures:
        e = {x.name: x.value for x in self.estimates}
        return PlantFigures(
            e["bending_stiffness_nm_per_rad"],
            e["damping_nms_per_rad"],
            (e["coil_gain_1"], e["coil_gain_2"], e["coil_gain_3"]),
            e["actuator_lag_s"],
        )


@dataclass
class FingerResult:
    """One finger's identification: the fit at the chosen dead time and its checks."""

    finger: int
    pulses: tuple[int, int, int]
    noise_counts: float
    offsets_m: tuple[float, float, float]
    fit: FingerFit
    chi2_by_dead_time: dict[int, float]
    measured_tilt: tuple[Array, Array]
    fitted_tilt: tuple[Array, Array]
    warnings: list[str] = field(default_factory=list)

    @property
    def trustworthy(self) -> bool:
        return not self.warnings

    @property
    def residual_ratio(self) -> float:
        return self.fit.residual_counts / self.noise_counts

    @property
    def best_dead_time_ticks(self) -> int:
        """This finger's own best dead time among those fitted."""
        return min(self.chi2_by_dead_time, key=self.chi2_by_dead_time.__getitem__)


@dataclass
class Identification:
    """The whole identification: per finger, and the figures shared by the fingers."""

    fingers: list[FingerResult]
    dead_time_ticks: int
    chi2_by_dead_time: dict[int, float]  # summed over the fingers
    actuator_lag_s: float  # the fingers' lags, weighted by their 1-sigma
    actuator_lag_sigma_s: float
    force_level: float
    period_s: float
    warnings: list[str] = field(default_factory=list)  # of the whole (dead time, ...)

    @property
    def trustworthy(self) -> bool:
        return not self.warnings and all(f.trustworthy for f in self.fingers)


def noise_counts(lvdt_counts: Array) -> float:
    """The LVDT noise [counts RMS] from the data alone: the median absolute third
    difference (a smooth motion's is far below a count at 2 kHz), as a Gaussian's sigma,
    at least the rounding's."""
    d3 = np.diff(lvdt_counts, n=3, axis=0)
    if d3.size == 0:
        return QUANTISATION_RMS_COUNTS
    sigma = 1.482602218505602 * float(np.median(np.abs(d3))) / math.sqrt(20.0)
    return max(sigma, QUANTISATION_RMS_COUNTS)


class FingerProblem:
    """One finger's data and model, and the fit at a given dead time."""

    def __init__(
        self,
        record: FingerRecord,
        params: FingerParams,
        period_s: float,
        nominal: Nominal,
        *,
        force_level: float,
        substeps: int,
    ) -> None:
        self.record = record
        self.params = params
        self.nominal = nominal
        self.model = FingerModel(
            params, period_s, record.coil, force_level=force_level, substeps=substeps
        )
        self.counts_per_m = params.lvdt_counts_per_m
        self.pulses = record.pulses()
        if not any(self.pulses):
            raise IdentifyError(
                f"finger {record.finger}: no coil fires in the recording, nothing to fit"
            )
        self.warnings: list[str] = []
        on = np.flatnonzero(record.coil)
        rest = int(on[0]) + 1  # rows 0 .. first command: no coil has acted yet
        if rest >= MIN_REST_TICKS:
            self.offsets_m = record.lvdt_m[:rest].mean(axis=0)
        else:
            self.offsets_m = np.zeros(3)
            self.warnings.append(
                f"the recording starts {rest} tick(s) before the first coil: fewer than "
                f"{MIN_REST_TICKS} ticks at rest to measure the LVDTs' zero (taken as 0)"
            )
        self.measured = record.lvdt_m - self.offsets_m
        self.measured_tilt = tilt_from_lvdt(params, self.measured)  # once: it never changes
        self.measured_counts = self.measured * self.counts_per_m
        self.noise = noise_counts(self.measured_counts)
        scale = [v if v > 0.0 else f for v, f in zip(nominal.vector(), _FLOOR_SCALE, strict=True)]
        self.scale = np.asarray(scale)
        self.active = np.array([True, True, *(n > 0 for n in self.pulses), True])
        for coil, n in enumerate(self.pulses, start=1):
            if n == 0:
                self.warnings.append(
                    f"coil {coil} never fires: its gain is not identified (kept at 1)"
                )
        self.evaluations = 0

    def x0(self) -> NDArray[np.float64]:
        x: NDArray[np.float64] = np.asarray(self.nominal.vector()) / self.scale
        return x

    def figures(self, x: NDArray[np.float64]) -> PlantFigures:
        v = x * self.scale
        return PlantFigures(
            float(v[0]), float(v[1]), (float(v[2]), float(v[3]), float(v[4])), float(v[5])
        )

    def residual(self, x: NDArray[np.float64], dead_time_ticks: int) -> NDArray[np.float64]:
        """Model minus measurement [counts], the three LVDTs of every tick."""
        self.evaluations += 1
        lvdt = self.model.lvdt_m(self.figures(x), dead_time_ticks)
        r: NDArray[np.float64] = (lvdt * self.counts_per_m - self.measured_counts).ravel()
        return r

    def fit(self, dead_time_ticks: int, start: NDArray[np.float64]) -> FingerFit:
        least_squares = scipy_least_squares()
        active = self.active
        full = np.clip(start.copy(), _LOWER, _UPPER)

        def fun(xa: NDArray[np.float64]) -> NDArray[np.float64]:
            x = full.copy()
            x[active] = xa
            return self.residual(x, dead_time_ticks)

        lo = np.asarray(_LOWER)[active]
        hi = np.asarray(_UPPER)[active]
        before = self.evaluations
        res = least_squares(
            fun,
            np.clip(full[active], lo, hi),
            bounds=(lo, hi),
            method="trf",
            diff_step=1e-6,
            x_scale="jac",
            xtol=1e-8,
            ftol=1e-8,
            gtol=1e-8,
            max_nfev=200,
        )
        x = full.copy()
        x[active] = res.x
        r = np.asarray(res.fun)
        m, n = r.size, int(active.sum())
        rss = float(r @ r)
        variance = rss / max(1, m - n)
        sigma_active = _sigmas(np.asarray(res.jac), variance)
        sigma = np.zeros(len(x))
        sigma[active] = sigma_active
        values = x * self.scale
        nominal = self.nominal.vector()
        estimates = [
            Estimate(
                name,
                float(values[i]),
                float(sigma[i] * self.scale[i]),
                float(nominal[i]),
                UNITS[i],
                bool(active[i]),
            )
            for i, name in enumerate(NAMES)
        ]
        p1, p2 = self.model.tilt(self.figures(x), dead_time_ticks)
        q1, q2 = self.measured_tilt
        tilt_error = np.degrees(np.hypot(p1 - q1, p2 - q2))
        return FingerFit(
            finger=self.record.finger,
            dead_time_ticks=dead_time_ticks,
            x=x,
            estimates=estimates,
            residual_counts=math.sqrt(rss / m),
            residual_deg=float(np.sqrt(np.mean(tilt_error**2))),
            chi2=rss / (self.noise * self.noise),
            evaluations=self.evaluations - before,
            iterations=int(res.njev or 0),
        )


def _sigmas(jac: NDArray[np.float64], variance: float) -> NDArray[np.float64]:
    """1-sigma of each parameter: ``sqrt(diag((J^T J)^-1) * variance)``; infinite for a
    parameter the data do not determine (a singular direction of ``J``)."""
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    if s.size == 0:
        return np.zeros(0)
    keep = s > s[0] * 1e-10
    inv = (vt[keep].T / s[keep] ** 2) @ vt[keep]
    out: NDArray[np.float64] = np.sqrt(np.maximum(np.diag(inv), 0.0) * variance)
    lost = np.abs(vt[~keep]).max(axis=0) > 1e-3 if (~keep).any() else np.zeros(len(s), bool)
    out[lost] = math.inf
    return out


def identify(
    records: Sequence[FingerRecord],
    params: Sequence[FingerParams],
    period_s: float,
    nominal: Sequence[Nominal],
    *,
    force_level: float = 1.0,
    substeps: int = 1,
    max_dead_time_ticks: int = 8,
    progress: Callable[[int], None] | None = None,
) -> Identification:
    """Identify each finger of ``records``; the dead time is shared by the fingers.
    ``params[f]`` and ``nominal[f]``: finger ``f``'s configured figures."""
    problems = [
        FingerProblem(
            r,
            params[r.finger],
            period_s,
            nominal[r.finger],
            force_level=force_level,
            substeps=substeps,
        )
        for r in records
    ]
    fits: dict[int, list[FingerFit]] = {}
    done = 0

    def total(n_dead: int, starts: list[NDArray[np.float64]]) -> float:
        nonlocal done
        row = []
        for problem, start in zip(problems, starts, strict=True):
            row.append(problem.fit(n_dead, start))
            done += 1
            if progress is not None:
                progress(done)
        fits[n_dead] = row
        return sum(f.chi2 for f in row)

    def warm(n_from: int, n_to: int) -> list[NDArray[np.float64]]:
        """The fit at ``n_from`` ticks, its lag moved by the change of dead time."""
        out = []
        for fit, problem in zip(fits[n_from], problems, strict=True):
            x = fit.x.copy()
            lag = x[5] * problem.scale[5] + (n_from - n_to) * period_s
            x[5] = max(lag, 0.1 * period_s) / problem.scale[5]
            out.append(x)
        return out

    n0 = min(max(nominal[0].dead_time_ticks, 0), max_dead_time_ticks)
    chi2 = {n0: total(n0, [p.x0() for p in problems])}
    best = n0
    # Walk downhill over whole ticks until both neighbours of the best are worse.
    while True:
        moved = False
        for n in (best - 1, best + 1):
            if 0 <= n <= max_dead_time_ticks and n not in chi2:
                chi2[n] = total(n, warm(best, n))
        better = min(chi2, key=chi2.__getitem__)
        if better != best:
            best, moved = better, True
        if not moved:
            break
    return _result(problems, fits, chi2, best, force_level, period_s, max_dead_time_ticks)


def _result(
    problems: list[FingerProblem],
    fits: dict[int, list[FingerFit]],
    chi2: dict[int, float],
    best: int,
    force_level: float,
    period_s: float,
    max_dead_time_ticks: int,
) -> Identification:
    fingers = []
    for i, problem in enumerate(problems):
        fit = fits[best][i]
        own = {n: row[i].chi2 for n, row in sorted(fits.items())}
        p1, p2 = problem.model.tilt(fit.figures(), best)
        result = FingerResult(
            finger=problem.record.finger,
            pulses=problem.pulses,
            noise_counts=problem.noise,
            offsets_m=(
                float(problem.offsets_m[0]),
                float(problem.offsets_m[1]),
                float(problem.offsets_m[2]),
            ),
            fit=fit,
            chi2_by_dead_time=own,
            measured_tilt=problem.measured_tilt,
            fitted_tilt=(p1, p2),
            warnings=list(problem.warnings),
        )
        _check_finger(result)
        fingers.append(result)
    warnings = []
    ranked = sorted(chi2, key=chi2.__getitem__)
    if len(ranked) > 1 and chi2[ranked[1]] - chi2[best] < MIN_DEAD_TIME_CHI2:
        warnings.append(
            f"dead time ambiguous: {best} and {ranked[1]} ticks fit almost as well "
            f"(chi-square {chi2[best]:.0f} and {chi2[ranked[1]]:.0f}): record sharper pulses"
        )
    if best == max_dead_time_ticks and best > 0:
        warnings.append(
            f"dead time at the end of the search ({best} ticks): raise --max-dead-time-ticks"
        )
    own_best = {f.finger: f.best_dead_time_ticks for f in fingers}
    if len(set(own_best.values())) > 1:
        text = ", ".join(f"finger {f}: {n}" for f, n in own_best.items())
        warnings.append(f"the fingers disagree on the dead time ({text} ticks)")
    lags = [
        (e.value, e.sigma)
        for f in fingers
        for e in f.fit.estimates
        if e.name == "actuator_lag_s" and math.isfinite(e.sigma)
    ]
    if lags and all(s > 0.0 for _, s in lags):
        w = [1.0 / (s * s) for _, s in lags]
        lag = sum(v * wi for (v, _), wi in zip(lags, w, strict=True)) / sum(w)
        lag_sigma = 1.0 / math.sqrt(sum(w))
    else:
        lag = float(np.mean([v for v, _ in lags])) if lags else 0.0
        lag_sigma = 0.0
    return Identification(
        fingers=fingers,
        dead_time_ticks=best,
        chi2_by_dead_time=dict(sorted(chi2.items())),
        actuator_lag_s=lag,
        actuator_lag_sigma_s=lag_sigma,
        force_level=force_level,
        period_s=period_s,
        warnings=warnings,
    )


def _check_finger(result: FingerResult) -> None:
    """Add the warnings that make a finger's figures not trustworthy."""
    fit = result.fit
    if result.residual_ratio > MAX_RESIDUAL_RATIO:
        result.warnings.append(
            f"residual {fit.residual_counts:.3g} counts RMS is {result.residual_ratio:.1f} "
            f"times the LVDT noise ({result.noise_counts:.3g} counts): the model does not "
            "explain this recording (wrong geometry, force level, wiring, a moving start?)"
        )
    for e in fit.estimates:
        if not e.fitted:
            continue
        if not math.isfinite(e.sigma):
            result.warnings.append(f"{e.name}: not determined by this recording")
        elif e.relative_sigma > MAX_RELATIVE_SIGMA:
            result.warnings.append(
                f"{e.name}: poorly identified (1-sigma {100 * e.relative_sigma:.0f} % of its value)"
            )
