"""Accuracy and cost of the velocity estimators on tilt-like signals.

Run ``python -m bench.bench_differentiators`` (about a second).  For each estimator, at its
default configuration, each signal, noise level and sampling rate it prints the max and
RMS error of the rate estimate [1/s] after a 0.1 s transient (the estimators start from
``dy0 = 0``), and the cost of one ``update`` call [us].

Signals (dimensionless, like the tilt components ``p1, p2``; exact derivatives known):

* ``sine``: ``0.3 sin(2 pi 3 t) + 0.1 sin(2 pi 11 t + 0.4)``, ``|y''| <= 584 1/s^2``;
* ``pieces``: bang-bang ``t^2`` pieces of 2-20 ms, ``|y''|`` up to 1000 1/s^2, signs
  chosen to follow a slow reference;
* ``coil``: ``y''`` constant over each sampling tick, +-600..900 1/s^2, its sign
  switched every tick by a sliding variable, as a firing coil does.

``--sweep`` prints the parameter sweeps behind the defaults of
``gripperd.estimation.config`` (about 10 s more).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.common import Section, Stopwatch
from gripperd.estimation import (
    Differentiator,
    EstimatorConfig,
    EstimatorKind,
    FilteredDifferenceConfig,
    InputFilterConfig,
    LevantConfig,
    LowPass,
    SosmConfig,
    make_differentiator,
)

Array = NDArray[np.float64]

RATES_HZ: tuple[int, ...] = (1000, 2000, 5000)
NOISE_RMS: tuple[float, ...] = (0.0, 1e-5, 1e-4)
DURATION_S = 1.0
TRANSIENT_S = 0.1
KINDS: tuple[EstimatorKind, ...] = ("sosm", "levant", "filtered_difference")


@dataclass(frozen=True)
class Signal:
    """Samples ``y`` and exact derivative ``dy`` [1/s] at ``period_s``; ``bound`` on |y''|."""

    name: str
    period_s: float
    y: Array
    dy: Array
    bound: float


def _times(period_s: float, duration_s: float) -> Array:
    return np.arange(round(duration_s / period_s) + 1, dtype=np.float64) * period_s


def sine_signal(period_s: float, duration_s: float = DURATION_S) -> Signal:
    """Two sines: amplitude 0.4, ``|y'| <= 12.6 1/s``, ``|y''| <= 584 1/s^2``."""
    t = _times(period_s, duration_s)
    w1, w2 = 2.0 * math.pi * 3.0, 2.0 * math.pi * 11.0
    y = 0.3 * np.sin(w1 * t) + 0.1 * np.sin(w2 * t + 0.4)
    dy = 0.3 * w1 * np.cos(w1 * t) + 0.1 * w2 * np.cos(w2 * t + 0.4)
    return Signal("sine", period_s, y, dy, 0.3 * w1**2 + 0.1 * w2**2)


def _sample_pieces(breaks: Array, accs: Array, t: Array) -> tuple[Array, Array]:
    """Exact ``y``, ``y'`` at ``t`` for ``y'' = accs[i]`` on ``[breaks[i], breaks[i+1])``."""
    h = np.diff(breaks)
    v_at = np.concatenate(([0.0], np.cumsum(accs * h)))
    y_at = np.concatenate(([0.0], np.cumsum(v_at[:-1] * h + 0.5 * accs * h * h)))
    i = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, len(accs) - 1)
    dt = t - breaks[i]
    return y_at[i] + v_at[i] * dt + 0.5 * accs[i] * dt * dt, v_at[i] + accs[i] * dt


def pieces_signal(
    period_s: float, duration_s: float = DURATION_S, bound: float = 1000.0, seed: int = 1
) -> Signal:
    """Bang-bang ``t^2`` pieces of 2-20 ms, ``|y''|`` in [0.75, 1] ``bound``."""
    rng = np.random.default_rng(seed)
    breaks, accs = [0.0], []
    t, y, v = 0.0, 0.0, 0.0
    while t < duration_s + 0.05:
        h = float(rng.uniform(0.002, 0.02))
        s = v + 20.0 * (y - 0.3 * math.sin(2.0 * math.pi * 2.0 * t))
        a = (-bound if s > 0.0 else bound) * float(rng.uniform(0.75, 1.0))
        y, v, t = y + v * h + 0.5 * a * h * h, v + a * h, t + h
        breaks.append(t)
        accs.append(a)
    ys, dys = _sample_pieces(np.array(breaks), np.array(accs), _times(period_s, duration_s))
    return Signal("pieces", period_s, ys, dys, bound)


def coil_signal(period_s: float, duration_s: float = DURATION_S, seed: int = 2) -> Signal:
    """``y''`` constant per tick, +-600..900 1/s^2, sign from a sliding variable."""
    rng = np.random.default_rng(seed)
    n = round(duration_s / period_s) + 1
    accs = np.empty(n)
    y, v = 0.0, 0.0
    for k in range(n):
        w, t = 2.0 * math.pi * 2.0, k * period_s
        s = v - 0.3 * w * math.cos(w * t) + 30.0 * (y - 0.3 * math.sin(w * t))
        a = (-1.0 if s > 0.0 else 1.0) * float(rng.uniform(600.0, 900.0))
        accs[k] = a
        y, v = y + v * period_s + 0.5 * a * period_s**2, v + a * period_s
    breaks = np.arange(n + 1, dtype=np.float64) * period_s
    ys, dys = _sample_pieces(breaks, accs, _times(period_s, duration_s))
    return Signal("coil", period_s, ys, dys, 900.0)


def quadratic_signal(period_s: float, duration_s: float = DURATION_S) -> Signal:
    """``400 t^2``: ``y'' = 800 1/s^2`` constant, from rest."""
    t = _times(period_s, duration_s)
    return Signal("quadratic", period_s, 400.0 * t * t, 800.0 * t, 800.0)


def cubic_signal(period_s: float, duration_s: float = DURATION_S) -> Signal:
    """``150 t^3``: ``y'' = 900 t``, up to 900 1/s^2 at 1 s, from rest."""
    t = _times(period_s, duration_s)
    return Signal("cubic", period_s, 150.0 * t**3, 450.0 * t * t, 900.0 * duration_s)


SIGNALS: dict[str, Callable[[float], Signal]] = {
    "sine": sine_signal,
    "pieces": pieces_signal,
    "coil": coil_signal,
}
#: The standard signals of the bound tables: a sine and two polynomials.
STANDARD: dict[str, Callable[[float], Signal]] = {
    "sine": sine_signal,
    "quadratic": quadratic_signal,
    "cubic": cubic_signal,
}


def noisy(signal: Signal, rms: float, seed: int = 3) -> list[float]:
    """The samples plus seeded white Gaussian noise of ``rms``, as plain floats."""
    if rms == 0.0:
        return [float(v) for v in signal.y]
    noise = np.random.default_rng(seed).normal(0.0, rms, signal.y.shape)
    return [float(v) for v in signal.y + noise]


def estimate(diff: Differentiator, samples: Sequence[float]) -> Array:
    """Rates after ``reset(samples[0], 0)`` and one ``update`` per later sample."""
    diff.reset(samples[0], 0.0)
    update = diff.update
    out = [0.0]
    out.extend(update(y) for y in samples[1:])
    return np.array(out)


def errors(rates: Array, signal: Signal) -> tuple[float, float]:
    """Max and RMS of ``rates - dy`` [1/s] after the transient."""
    skip = round(TRANSIENT_S / signal.period_s)
    err = rates[skip:] - signal.dy[skip:]
    return float(np.max(np.abs(err))), float(np.sqrt(np.mean(err * err)))


def cost_us(diff: Differentiator, samples: Sequence[float], repeat: int = 5) -> float:
    """Best-of-``repeat`` time of one ``update`` [us], the bare loop's time subtracted."""
    update = diff.update
    best, bare = math.inf, math.inf
    for _ in range(repeat):
        diff.reset(samples[0], 0.0)
        t0 = time.perf_counter()
        for y in samples:
            update(y)
        t1 = time.perf_counter()
        for y in samples:  # noqa: B007 - the bare loop is the baseline
            pass
        t2 = time.perf_counter()
        best, bare = min(best, t1 - t0), min(bare, t2 - t1)
    return (best - bare) / len(samples) * 1e6


def _header(cols: Sequence[str]) -> list[str]:
    return ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]


def main_table() -> list[str]:
    """The markdown table of every default estimator, signal, noise level and rate."""
    cols = ["estimator", "signal", "noise rms"]
    cols += [f"{r // 1000} kHz max / rms [1/s]" for r in RATES_HZ]
    cols += ["us/update"]
    lines = _header(cols)
    signals = {(name, r): make(1.0 / r) for name, make in SIGNALS.items() for r in RATES_HZ}
    for kind in KINDS:
        cfg = EstimatorConfig(kind=kind)
        for name in SIGNALS:
            for rms in NOISE_RMS:
                cells, costs = [], []
                for r in RATES_HZ:
                    sig = signals[(name, r)]
                    samples = noisy(sig, rms)
                    diff = make_differentiator(cfg, sig.period_s)
                    mx, rm = errors(estimate(diff, samples), sig)
                    cells.append(f"{mx:.3f} / {rm:.3f}")
                    costs.append(cost_us(diff, samples))
                cost = f"{statistics.median(costs):.2f}"
                lines.append(f"| {kind} | {name} | {rms:g} | " + " | ".join(cells) + f" | {cost} |")
    return lines


# --- sweeps behind the defaults ---------------------------------------------------------


def _cases(noises: Sequence[float]) -> list[tuple[Signal, list[float]]]:
    return [
        (sig, noisy(sig, rms))
        for make in SIGNALS.values()
        for r in RATES_HZ
        for sig in (make(1.0 / r),)
        for rms in noises
    ]


def _score(
    build: Callable[[float], Differentiator],
    cases: Sequence[tuple[Signal, list[float]]],
    pre: Callable[[float], Callable[[float], float]] | None = None,
) -> tuple[float, float, float]:
    """(worst max, worst RMS, mean RMS) [1/s] of the rate error over ``cases``."""
    maxes, rmss = [], []
    for sig, samples in cases:
        fed = samples
        if pre is not None:
            f = pre(sig.period_s)
            fed = [f(y) for y in samples]
        mx, rm = errors(estimate(build(sig.period_s), fed), sig)
        maxes.append(mx)
        rmss.append(rm)
    return max(maxes), max(rmss), statistics.fmean(rmss)


def _per_rate(build: Callable[[float], Differentiator], noises: Sequence[float]) -> list[str]:
    """Mean RMS error per sampling rate, as cells."""
    out = []
    for r in RATES_HZ:
        cases = [(s, y) for s, y in _cases(noises) if round(1.0 / s.period_s) == r]
        out.append(f"{_score(build, cases)[2]:.3f}")
    return out


def sweep() -> list[str]:
    """Tables of the error against each default's neighbours."""
    lines: list[str] = []
    quiet, loud = (0.0,), (1e-4,)
    base = SosmConfig()
    lines += ["", "SOSM: mean RMS rate error [1/s] per rate; worst max over all cases", ""]
    cols = ["vm", "gain_ratio", "substeps", "bound H"]
    cols += [f"{r // 1000} kHz quiet" for r in RATES_HZ]
    cols += [f"{r // 1000} kHz 1e-4" for r in RATES_HZ]
    lines += _header([*cols, "worst max"])
    grid = [(vm, g, 4) for vm in (1200.0, 1300.0, 1500.0, 2000.0) for g in (1.5, 1.7, 2.0, 3.0)]
    grid += [(1500.0, 1.5, n) for n in (1, 2, 8, 16)]
    all_cases = _cases((0.0, 1e-4))
    for vm, g, n in grid:
        cfg = replace(base, vm=vm, gain_ratio=g, substeps=n)
        build = _builder(EstimatorConfig(kind="sosm", sosm=cfg))
        worst = _score(build, all_cases)[0]
        cells = _per_rate(build, quiet) + _per_rate(build, loud)
        row = [f"{vm:g}", f"{g:g}", str(n), f"{cfg.guaranteed_bound():g}", *cells]
        lines.append("| " + " | ".join([*row, f"{worst:.2f}"]) + " |")
    lines += ["", "Levant: same columns", ""]
    lines += _header(["L", *cols[4:], "worst max"])
    for lip in (800.0, 1000.0, 1200.0, 1300.0, 1500.0, 2000.0):
        build = _builder(EstimatorConfig(kind="levant", levant=LevantConfig(lipschitz=lip)))
        worst = _score(build, all_cases)[0]
        cells = _per_rate(build, quiet) + _per_rate(build, loud)
        lines.append("| " + " | ".join([f"{lip:g}", *cells, f"{worst:.2f}"]) + " |")
    lines += ["", "Filtered difference: same columns", ""]
    lines += _header(["cutoff Hz", *cols[4:], "worst max"])
    for fc in (150.0, 200.0, 300.0, 400.0, 500.0, 600.0):
        fd = FilteredDifferenceConfig(cutoff_hz=fc)
        build = _builder(EstimatorConfig(kind="filtered_difference", filtered_difference=fd))
        worst = _score(build, all_cases)[0]
        cells = _per_rate(build, quiet) + _per_rate(build, loud)
        lines.append("| " + " | ".join([f"{fc:g}", *cells, f"{worst:.2f}"]) + " |")
    lines += _input_filter_sweep()
    return lines


def _input_filter_sweep() -> list[str]:
    """Default SOSM behind the input filter: worst max, worst RMS, mean RMS per noise."""
    lines = ["", "SOSM behind the input filter: worst max / mean RMS [1/s], all rates", ""]
    lines += _header(["input filter", "quiet", "1e-5", "1e-4"])
    build = _builder(EstimatorConfig())
    per_noise = {rms: _cases((rms,)) for rms in NOISE_RMS}
    for fc in (None, 200.0, 300.0, 500.0, 1000.0):
        cells = []
        for rms in NOISE_RMS:
            pre = None if fc is None else _filter_builder(fc)
            worst, _, mean = _score(build, per_noise[rms], pre)
            cells.append(f"{worst:.2f} / {mean:.3f}")
        label = "off" if fc is None else f"{fc:g} Hz"
        lines.append("| " + " | ".join([label, *cells]) + " |")
    return lines


def _builder(cfg: EstimatorConfig) -> Callable[[float], Differentiator]:
    return lambda period_s: make_differentiator(cfg, period_s)


def _filter_builder(cutoff_hz: float) -> Callable[[float], Callable[[float], float]]:
    def build(period_s: float) -> Callable[[float], float]:
        lp = LowPass(InputFilterConfig(enabled=True, cutoff_hz=cutoff_hz), period_s)
        lp.reset(0.0)
        return lp.update

    return build


# --- against Levant's error bounds ------------------------------------------------------

#: Sampling steps of the bound tables [s]: 1, 2, 5 and 10 kHz.
BOUND_STEPS_S: tuple[float, ...] = (1e-3, 5e-4, 2e-4, 1e-4)
#: Bounds of the uniform noise of the noise table, at the finest step.
BOUND_NOISE: tuple[float, ...] = (1e-5, 1e-4, 1e-3, 1e-2)
#: Levant's constants as measured on this project's signals (``LevantDifferentiator``):
#: ``|z0 - f| <= 4.5 L T^2``, ``|z1 - f'| <= 3.4 L T``, with noise ``+ 1.4 sqrt(L eps)``.
MU0_MEASURED = 4.5
MU1_MEASURED = 3.4
MU_EPS_MEASURED = 1.4


def bounded_noise(signal: Signal, eps: float, seed: int = 4) -> list[float]:
    """The samples plus uniform noise in ``[-eps, eps]`` (Levant's bounded-noise setting)."""
    noise = np.random.default_rng(seed).uniform(-eps, eps, signal.y.shape)
    return [float(v) for v in signal.y + noise]


def estimate_both(diff: Differentiator, samples: Sequence[float]) -> tuple[Array, Array]:
    """``value`` and ``rate`` after each sample (``reset`` on the first, ``dy0 = 0``)."""
    diff.reset(samples[0], 0.0)
    values, rates = [diff.value], [diff.rate]
    for y in samples[1:]:
        diff.update(y)
        values.append(diff.value)
        rates.append(diff.rate)
    return np.array(values), np.array(rates)


def max_errors(
    diff: Differentiator, samples: Sequence[float], signal: Signal
) -> tuple[float, float]:
    """``max |z0 - f|`` and ``max |z1 - f'|`` after the transient (true, noise-free f)."""
    values, rates = estimate_both(diff, samples)
    skip = round(TRANSIENT_S / signal.period_s)
    e0 = float(np.max(np.abs(values[skip:] - signal.y[skip:])))
    e1 = float(np.max(np.abs(rates[skip:] - signal.dy[skip:])))
    return e0, e1


def slope(xs: Sequence[float], ys: Sequence[float]) -> float:
    """Least-squares slope of ``log y`` against ``log x``."""
    lx, ly = np.log(np.asarray(xs)), np.log(np.maximum(np.asarray(ys), 1e-300))
    return float(np.polyfit(lx, ly, 1)[0])


def bound_figures(steps: Sequence[float], noises: Sequence[float]) -> dict[str, Any]:
    """Errors of every default estimator on the standard signals: quiet per step, noisy
    at the finest step."""
    lip = LevantConfig().lipschitz
    quiet: dict[str, dict[str, list[tuple[float, float]]]] = {}
    loud: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for kind in KINDS:
        cfg = EstimatorConfig(kind=kind)
        quiet[kind], loud[kind] = {}, {}
        for name, make in STANDARD.items():
            row = []
            for t in steps:
                sig = make(t)
                row.append(max_errors(make_differentiator(cfg, t), [float(v) for v in sig.y], sig))
            quiet[kind][name] = row
            fine = make(min(steps))
            loud[kind][name] = [
                max_errors(make_differentiator(cfg, fine.period_s), bounded_noise(fine, eps), fine)
                for eps in noises
            ]
    return {"L": lip, "steps": list(steps), "noises": list(noises), "quiet": quiet, "noisy": loud}


def bound_tables(fig: dict[str, Any]) -> list[str]:
    """Markdown: the measured constants mu0, mu1 per step, the scalings, the noise table."""
    lip, steps, noises = fig["L"], fig["steps"], fig["noises"]
    cols = ["estimator", "signal"]
    cols += [f"T {t * 1e3:g} ms: mu0 / mu1" for t in steps]
    cols += ["slope e0 vs T", "slope e1 vs T"]
    lines = _header(cols)
    for kind in KINDS:
        for name, row in fig["quiet"][kind].items():
            cells = [
                f"{e0 / (lip * t * t):.2f} / {e1 / (lip * t):.2f}"
                for (e0, e1), t in zip(row, steps, strict=True)
            ]
            s0 = slope(steps, [e0 for e0, _ in row])
            s1 = slope(steps, [e1 for _, e1 in row])
            lines.append(f"| {kind} | {name} | " + " | ".join(cells) + f" | {s0:.2f} | {s1:.2f} |")
    t = min(steps)
    lines += [
        "",
        f"With uniform noise in [-eps, eps] at T = {t * 1e3:g} ms (L T = {lip * t:.3g} 1/s):",
        "",
    ]
    cols = ["estimator", "signal"]
    cols += [f"eps {e:g}: e0/eps, e1/sqrt(L eps)" for e in noises]
    cols += ["slope e1 vs eps (two largest)", "e1 / (3.4 L T + 1.4 sqrt(L eps)), worst"]
    lines += _header(cols)
    for kind in KINDS:
        for name, row in fig["noisy"][kind].items():
            cells = [
                f"{e0 / e:.2f}, {e1 / math.sqrt(lip * e):.2f}"
                for (e0, e1), e in zip(row, noises, strict=True)
            ]
            s1 = slope(noises[-2:], [e1 for _, e1 in row[-2:]])
            worst = max(
                e1 / (MU1_MEASURED * lip * t + MU_EPS_MEASURED * math.sqrt(lip * e))
                for (_, e1), e in zip(row, noises, strict=True)
            )
            lines.append(
                f"| {kind} | {name} | " + " | ".join(cells) + f" | {s1:.2f} | {worst:.2f} |"
            )
    return lines


def levant_verdict(fig: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The largest constants Levant's differentiator needed, against the measured ones."""
    lip, steps = fig["L"], fig["steps"]
    mu0 = max(
        e0 / (lip * t * t)
        for row in fig["quiet"]["levant"].values()
        for (e0, _), t in zip(row, steps, strict=True)
    )
    mu1 = max(
        e1 / (lip * t)
        for row in fig["quiet"]["levant"].values()
        for (_, e1), t in zip(row, steps, strict=True)
    )
    t = min(steps)
    noisy = max(
        e1 / (MU1_MEASURED * lip * t + MU_EPS_MEASURED * math.sqrt(lip * e))
        for row in fig["noisy"]["levant"].values()
        for (_, e1), e in zip(row, fig["noises"], strict=True)
    )
    ok = mu0 <= MU0_MEASURED and mu1 <= MU1_MEASURED and noisy <= 1.0
    text = (
        f"Levant's differentiator, noise-free: max mu0 = {mu0:.2f}, max mu1 = {mu1:.2f} over "
        f"the signals and steps (bounds |z0 - f| <= mu0 L T^2, |z1 - f'| <= mu1 L T; the "
        f"project's measured constants {MU0_MEASURED:g} and {MU1_MEASURED:g}); with noise, "
        f"the worst e1 / ({MU1_MEASURED:g} L T + {MU_EPS_MEASURED:g} sqrt(L eps)) = {noisy:.2f}: "
        f"**{'within' if ok else 'outside'} the bounds**."
    )
    return text, {"mu0": mu0, "mu1": mu1, "noisy_ratio": noisy, "within": ok}


def plot_bounds(fig: dict[str, Any], path: Path) -> bool:
    """Rate error against T (quiet) and against eps (noisy), with Levant's bound lines."""
    try:
        import matplotlib  # noqa: PLC0415 - optional

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
    except ImportError:
        return False
    lip, steps, noises = fig["L"], np.array(fig["steps"]), np.array(fig["noises"])
    f, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    markers = {"sosm": "o", "levant": "s", "filtered_difference": "^"}
    for kind in KINDS:
        for name, row in fig["quiet"][kind].items():
            a.loglog(
                steps * 1e3,
                [e1 for _, e1 in row],
                marker=markers[kind],
                lw=0.8,
                label=f"{kind}, {name}",
            )
        for name, row in fig["noisy"][kind].items():
            b.loglog(
                noises, [e1 for _, e1 in row], marker=markers[kind], lw=0.8, label=f"{kind}, {name}"
            )
    a.loglog(steps * 1e3, MU1_MEASURED * lip * steps, "k--", label=f"{MU1_MEASURED:g} L T")
    t = float(steps.min())
    b.loglog(
        noises,
        MU1_MEASURED * lip * t + MU_EPS_MEASURED * np.sqrt(lip * noises),
        "k--",
        label=f"{MU1_MEASURED:g} L T + {MU_EPS_MEASURED:g} sqrt(L eps)",
    )
    a.set_xlabel("sampling step T [ms]")
    a.set_ylabel("max |z1 - f'| [1/s]")
    a.set_title("noise-free")
    b.set_xlabel("noise bound eps")
    b.set_title(f"uniform noise, T = {t * 1e3:g} ms")
    for ax in (a, b):
        ax.grid(True, which="both", alpha=0.3)
    b.legend(fontsize=6, ncol=2)
    f.tight_layout()
    f.savefig(path, dpi=90)
    plt.close(f)
    return True


def section(quick: bool = False, out: Path | None = None) -> Section:
    """The report's section."""
    watch = Stopwatch()
    steps = BOUND_STEPS_S[:2] if quick else BOUND_STEPS_S
    noises = BOUND_NOISE[-2:] if quick else BOUND_NOISE
    fig = bound_figures(steps, noises)
    verdict, data = levant_verdict(fig)
    lines = [
        "Each estimator at its default configuration (`gripperd.estimation.config`), reset "
        "with dy0 = 0, errors after a 0.1 s transient. The bound tables normalise every "
        f"estimator by Levant's L = {fig['L']:g} 1/s^2 (the default `levant.lipschitz`; the "
        "signals' |f''| <= 900): mu0 = max|z0 - f| / (L T^2), mu1 = max|z1 - f'| / (L T); "
        "Levant's theory: both bounded by constants without noise (slopes 2 and 1 against "
        "T), and |z1 - f'| ~ sqrt(L eps) with noise bounded by eps (slope 1/2). "
        "`python -m bench.bench_differentiators`.",
        "",
        verdict,
        "",
        *bound_tables(fig),
        "",
        "Gaussian LVDT-like noise (rms), standard and coil-like signals at 1, 2, 5 kHz, "
        "max / RMS rate error [1/s] and the cost of one update:",
        "",
        *main_table(),
    ]
    plots = []
    if out is not None and plot_bounds(fig, out / "differentiators.png"):
        plots.append("differentiators.png")
        lines += ["", "![rate error against T and eps](differentiators.png)"]
    data["figures"] = fig
    return Section(
        "differentiators", "Differentiators alone", "\n".join(lines), data, plots, watch.seconds
    )


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--sweep", action="store_true", help="also print the parameter sweeps")
    parser.add_argument("--no-bounds", action="store_true", help="skip Levant's bound tables")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    lines = main_table()
    if not args.no_bounds:
        fig = bound_figures(BOUND_STEPS_S, BOUND_NOISE)
        lines += ["", levant_verdict(fig)[0], "", *bound_tables(fig)]
    if args.sweep:
        lines += sweep()
    print("\n".join(lines))
    print(f"\n({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
