"""How a simulation shows poses: phi only where it is defined, the tilt plane everywhere.

``gripperd.poses.polar_deg``/``plane_deg`` are the numpy twins of
``gripperd.display``; the trace of ``config/scenarios/centre.yaml`` (fingers driven through
the centre) and its figure are checked against that rule (issue 10: the plot wandered to
-800 deg of phi there).
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest

from gripperd import display
from gripperd.batch.metrics import tip_angle_deg
from gripperd.batch.output import TRACE_COLUMNS, trace_columns, trace_csv
from gripperd.compose import run_scenario
from gripperd.plot import defined_phi_deg, figure, unwrap_segments_deg
from gripperd.poses import plane_deg, polar_deg
from gripperd.scenario.format import load_scenario
from gripperd.schema import load_config
from hal.model.kinematics import angle_between_tips

ROOT = Path(__file__).resolve().parent.parent


def test_polar_and_plane_are_display_on_arrays() -> None:
    rng = np.random.default_rng(3)
    p = np.concatenate(
        [
            rng.normal(0.0, 0.3, (500, 2)),
            rng.normal(0.0, 0.01, (500, 2)),  # within a degree of the centre
            [[0.0, 0.0], [math.nan, 0.0], [-0.5, -0.0], [-0.5, 0.0], [2.0, 0.0]],
        ]
    )
    alpha, phi = polar_deg(p)
    x, y = plane_deg(p)
    for i, (p1, p2) in enumerate(p):
        want = (*display.polar_deg(p1, p2), *display.plane_deg(p1, p2))
        got = (alpha[i], phi[i], x[i], y[i])
        for g, w in zip(got, want, strict=True):
            assert (math.isnan(g) and math.isnan(w)) or g == pytest.approx(w, abs=1e-12), i
    assert np.isnan(phi[alpha < display.PHI_MIN_ALPHA_DEG]).all()
    assert np.isfinite(phi[alpha >= display.PHI_MIN_ALPHA_DEG]).all()
    assert phi[-3] == 180.0  # (-180, 180]: -0.0 is not -180
    assert (x[-5], y[-5]) == (0.0, 0.0)


def test_unwrap_segments_never_across_a_gap() -> None:
    nan = math.nan
    phi = np.array([170, 179, -179, -170, nan, nan, -170, 179, 170, nan, 5.0])
    out = unwrap_segments_deg(phi)
    assert out[:4].tolist() == [170, 179, 181, 190]  # through +-180: no jump
    assert np.isnan(out[[4, 5, 9]]).all()
    assert out[6:9].tolist() == [-170, -181, -190]  # starts again in (-180, 180]
    assert out[10] == 5.0
    # Beside a target at 180, a run starting at -179 is drawn at 181, not 359 deg away.
    assert unwrap_segments_deg(np.array([-179.0, -178.0]), np.full(2, 180.0)).tolist() == [
        181.0,
        182.0,
    ]
    assert np.isnan(unwrap_segments_deg(np.full(3, nan))).all()


@pytest.fixture(scope="module")
def centre() -> dict[str, np.ndarray]:
    """The trace of centre.yaml (fingers through the centre and held there), parsed back."""
    config = load_config(ROOT / "config" / "sim.yaml")
    result = run_scenario(config, load_scenario(ROOT / "config" / "scenarios" / "centre.yaml"))
    text = trace_csv(result).decode()
    assert ",nan" not in text  # not a number is an empty field, as in a recording
    data = np.genfromtxt(io.StringIO(text), delimiter=",", names=True)
    assert data.dtype.names == TRACE_COLUMNS
    columns = {n: np.asarray(data[n], dtype=float) for n in TRACE_COLUMNS}
    assert columns.keys() == trace_columns(result).keys()
    return columns


@pytest.mark.slow
def test_centre_trace_has_phi_only_where_it_is_defined(centre: dict[str, np.ndarray]) -> None:
    for pose in ("", "_ref", "_target", "_meas"):
        alpha, phi = centre[f"alpha{pose}_deg"], centre[f"phi{pose}_deg"]
        x, y = centre[f"x{pose}_deg"], centre[f"y{pose}_deg"]
        below = alpha < display.PHI_MIN_ALPHA_DEG
        assert below.any(), pose  # the scenario goes through the centre
        assert (~below).any(), pose
        assert np.isnan(phi[below]).all(), pose
        assert np.isfinite(phi[~below]).all(), pose
        assert np.isfinite(x).all(), pose
        assert np.isfinite(y).all(), pose
        assert np.allclose(np.hypot(x, y), alpha, atol=1e-4), pose


@pytest.mark.slow
def test_centre_figure_draws_phi_where_defined_and_no_wandering(
    centre: dict[str, np.ndarray],
) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415 - the plot extra, only here

    fig = figure(centre, [0, 1, 2])
    try:
        for row in range(3):
            ax_phi = fig.axes[5 * row + 2]
            f = centre["finger"] == row
            for line in ax_phi.lines:
                drawn = np.asarray(line.get_ydata(), dtype=float)
                pose = {"phi": "", "phi ref": "_ref", "phi target": "_target"}[line.get_label()]
                alpha = centre[f"alpha{pose}_deg"][f]
                assert np.array_equal(np.isnan(drawn), alpha < display.PHI_MIN_ALPHA_DEG)
                # One turn at most: the whole-signal unwrap wandered to -800 deg here.
                assert np.nanmax(np.abs(drawn)) <= 360.0
            assert np.array_equal(
                np.asarray(fig.axes[5 * row + 1].lines[0].get_ydata()), centre["x_deg"][f]
            )
    finally:
        plt.close(fig)
    alpha = centre["alpha_deg"]
    assert np.isnan(defined_phi_deg(alpha, np.zeros_like(alpha))[alpha < 1.0]).all()


def test_the_metrics_tip_angle_is_the_kinematics_one_value_by_value() -> None:
    """``tip_angle_deg`` on arrays against ``angle_between_tips`` on floats: the metrics,
    the status and the supervisor measure one error."""
    rng = np.random.default_rng(7)
    alpha = rng.uniform(0.0, math.radians(60.0), (500, 2))
    phi = rng.uniform(-math.pi, math.pi, (500, 2))
    p = np.stack([np.sin(alpha) * np.cos(phi), np.sin(alpha) * np.sin(phi)], axis=-1)
    got = tip_angle_deg(p[:, 0], p[:, 1])
    for k in range(len(p)):
        want = math.degrees(angle_between_tips(*p[k, 0], *p[k, 1]))
        assert abs(got[k] - want) < 1e-9
    assert got[0] > 0.0  # not all zero
