"""The noise levels by restricted maximum likelihood, on linear models with known levels."""

import dataclasses

import numpy as np
import pytest

from mmv.calibration.noise_levels import (
    LinearisedRows,
    _log_hyperprior,
    _log_hyperprior_gradient,
    estimate_levels,
    fold_steps,
    level_uncertainty,
    restricted_log_likelihood,
    restricted_log_likelihood_gradient,
)
from mmv.calibration.stations import JointPrior

from .conftest import ARM_CAMERA, arm_stations

TRUE = np.array([0.4, 0.002, 0.3])  # px, rad, mm


def linear_rows(seed: int, n_stations: int = 40, corners: int = 30,
                levels: np.ndarray = TRUE) -> tuple[LinearisedRows, np.ndarray]:
    """A linear model shaped like the refinement's: 12 shared unknowns, 6 per station, each
    station's corner rows on the shared and its own unknowns, its prior rows on its own.
    Returns the rows at dz = 0 and the true dz."""
    rng = np.random.default_rng(seed)
    P = 12 + 6 * n_stations
    dz_true = rng.normal(0, 1e-2, P)
    A, e, sid = [], [], []
    cols, es = [], []
    for i in range(n_stations):
        c = np.arange(12 + 6 * i, 18 + 6 * i)
        Ai = np.zeros((2 * corners, P))
        Ai[:, :12] = rng.normal(0, 50, (2 * corners, 12))
        Ai[:, c] = rng.normal(0, 50, (2 * corners, 6))
        noise = rng.normal(0, levels[0], 2 * corners)
        A.append(Ai)
        e.append(noise - Ai @ dz_true)  # e(dz_true) is the noise
        sid.append(np.full(2 * corners, i))
        reading = np.r_[rng.normal(0, levels[1], 3), rng.normal(0, levels[2], 3)]
        cols.append(c)
        es.append(reading - dz_true[c])
    n = n_stations
    rows = LinearisedRows.from_jacobian(np.concatenate(e), np.vstack(A), np.ones(2 * corners * n),
                                        np.concatenate(sid), cols, es, [np.ones(6)] * n,
                                        [np.eye(6)] * n, [None] * n)
    return rows, dz_true, (np.concatenate(e), np.vstack(A), np.concatenate(sid), cols, es)


FREE = (True, True, True)


def test_the_levels_converge_to_the_simulated_ones():
    est = np.array([estimate_levels(linear_rows(seed)[0], TRUE * 2, TRUE * 3, FREE, 1e-6,
                                    1.0) for seed in range(6)])
    # 2400 corner rows and 120 rows per robot level: a few per cent on the corners, about
    # 1 / sqrt(2 * 120) = 6% on each robot level per session, less in the median of six.
    np.testing.assert_allclose(np.median(est, axis=0), TRUE, rtol=0.08)


def test_the_maximum_does_not_depend_on_where_the_search_starts():
    rows = linear_rows(1)[0]
    a = estimate_levels(rows, TRUE / 5, TRUE, FREE, 1e-6, 1.0)
    b = estimate_levels(rows, TRUE * 5, TRUE, FREE, 1e-6, 1.0)
    np.testing.assert_allclose(a, b, rtol=1e-4)


@pytest.mark.parametrize("fixed", [0.9, 0.05, 0.1])
def test_a_fixed_level_stays_where_it_is(fixed):
    """Exactly: 0.05 and 0.1 do not survive exp(log(x)), 0.9 does."""
    rows = linear_rows(2)[0]
    est = estimate_levels(rows, np.array([fixed, *TRUE[1:]]), TRUE, (False, True, True), 1e-6,
                          1.0)
    assert est[0] == fixed


def whitened(raw, levels: np.ndarray) -> np.ndarray:
    """The stacked whitened Jacobian: corner rows, then each station's six prior rows."""
    _, A, _, cols_all, _ = raw
    blocks = [A / levels[0]]
    w = 1 / np.r_[[levels[1]] * 3, [levels[2]] * 3]
    for cols in cols_all:
        S = np.zeros((6, A.shape[1]))
        S[np.arange(6), cols] = w
        blocks.append(S)
    return np.vstack(blocks)


def test_the_levels_spread_is_that_of_a_variance_on_its_rows():
    rows, _, raw = linear_rows(3, n_stations=20)
    est = estimate_levels(rows, TRUE, TRUE, FREE, 1e-6, 0.0)
    lv = level_uncertainty(rows, est, TRUE, FREE, 0.0)
    sd = np.sqrt(np.diag(lv.phi_covariance))
    # log sigma estimated on f degrees of freedom has variance 1 / (2 f), f the redundancy
    # sum(1 - h) of its rows (h the hat matrix's diagonal).
    J = whitened(raw, est)
    h = np.einsum("ij,ji->i", J, np.linalg.pinv(J))
    nc = len(raw[0])
    prior = (1 - h[nc:]).reshape(-1, 6)
    for k, f in enumerate([np.sum(1 - h[:nc]), prior[:, :3].sum(), prior[:, 3:].sum()]):
        assert sd[k] == pytest.approx(1 / np.sqrt(2 * f), rel=0.15)
    assert lv.x_covariance().shape == (6, 6)


def test_the_weighted_solution_is_the_least_squares_one():
    rows, dz_true, raw = linear_rows(4, n_stations=10)
    ll, dz = restricted_log_likelihood(rows, TRUE)
    e, A, _, _, es = raw
    w = 1 / np.r_[[TRUE[1]] * 3, [TRUE[2]] * 3]
    rhs = np.concatenate([-e / TRUE[0]] + [-w * ei for ei in es])
    J = whitened(raw, TRUE)
    direct = np.linalg.lstsq(J, rhs, rcond=None)[0]
    np.testing.assert_allclose(dz, direct[:12], atol=1e-10)
    assert np.abs(dz - dz_true[:12])[:6].max() < 1e-3
    # The likelihood itself, from the stacked system: -1/2 (|r|^2 + log det Sigma + log det N).
    r = J @ direct - rhs
    logdet_sigma = 2 * (len(e) * np.log(TRUE[0]) + 30 * np.log(TRUE[1] * TRUE[2]))
    direct_ll = -0.5 * (r @ r + logdet_sigma + np.linalg.slogdet(J.T @ J)[1])
    assert ll == pytest.approx(direct_ll, rel=1e-9)


def test_a_station_left_out_is_the_model_built_without_it():
    rows, _, (e, A, sid, cols, es) = linear_rows(5, n_stations=8)
    keep = sid != 3
    cols_keep = np.setdiff1d(np.arange(A.shape[1]), cols[3])
    index = {c: k for k, c in enumerate(cols_keep)}
    others = [j for j in range(8) if j != 3]
    built = LinearisedRows.from_jacobian(
        e[keep], A[np.ix_(keep, cols_keep)], np.ones(keep.sum()),
        np.array([others.index(j) for j in sid[keep]]),
        [np.array([index[c] for c in cols[j]]) for j in others], [es[j] for j in others],
        [np.ones(6)] * 7, [np.eye(6)] * 7, [None] * 7)
    a, dz_a = restricted_log_likelihood(rows.without_station(3), TRUE)
    b, dz_b = restricted_log_likelihood(built, TRUE)
    assert a == pytest.approx(b, rel=1e-12)
    np.testing.assert_allclose(dz_a, dz_b, atol=1e-12)


def test_fold_steps_move_x_as_the_solves_without_each_station():
    rows = linear_rows(6, n_stations=6)[0]
    steps = fold_steps(rows, TRUE, TRUE, FREE, 1e-6, 1.0)
    assert steps.shape == (6, 6)
    for i in (0, 4):
        fold = rows.without_station(i)
        lv = estimate_levels(fold, TRUE, TRUE, FREE, 1e-6, 1.0)
        np.testing.assert_allclose(steps[i], restricted_log_likelihood(fold, lv)[1][:6])
    # Each station moves X a little, not nothing.
    assert np.all(np.abs(steps).max(axis=1) > 0)


def field_rows(rng, n: int, levels: np.ndarray, prior_e, corners: int = 10):
    """A linear model with an error field: 12 shared pose unknowns, then the field's 18, then
    6 per station; corners on the poses and the station's own, prior rows on its own and the
    field through a random (6, 18) H. ``prior_e(H)`` gives a station's prior residual.
    Returns the rows (field at 0) and the stacked parts (A, e, cols, es, H)."""
    nf = 18
    m = 12 + nf
    P = m + 6 * n
    A, e, sid, cols, es, H = [], [], [], [], [], []
    for i in range(n):
        c = np.arange(m + 6 * i, m + 6 + 6 * i)
        Ai = np.zeros((2 * corners, P))
        Ai[:, :12] = rng.normal(0, 50, (2 * corners, 12))
        Ai[:, c] = rng.normal(0, 50, (2 * corners, 6))
        A.append(Ai)
        e.append(rng.normal(0, levels[0], 2 * corners))
        sid.append(np.full(2 * corners, i))
        cols.append(c)
        H.append(rng.normal(0, 1.0, (6, nf)))
        es.append(prior_e(H[-1]))
    e, A = np.concatenate(e), np.vstack(A)
    return e, A, np.concatenate(sid), cols, es, H


def test_with_an_error_field_the_likelihood_is_the_stacked_systems():
    """Shared field unknowns that every station's prior rows meet (``prior_e + ds - H dx``)
    and prior rows of their own (``f / tau``): the eliminated form equals the dense one."""
    rng = np.random.default_rng(8)
    n, nf = 7, 18
    m = 12 + nf
    P = m + 6 * n
    levels = np.array([0.4, 0.002, 0.3, 0.001, 0.2])
    e, A, sid, cols, es, H = field_rows(rng, n, levels, lambda H: rng.normal(0, 1e-3, 6))
    f0 = rng.normal(0, 1e-3, nf)
    rows = LinearisedRows.from_jacobian(e, A, np.ones(len(e)), sid, cols, es, [np.ones(6)] * n,
                                        [np.eye(6)] * n, [None] * n, H, f0, 12)
    ll, dz = restricted_log_likelihood(rows, levels)
    # The dense whitened system: corner rows, each station's prior rows, the field's rows.
    w = 1 / np.r_[[levels[1]] * 3, [levels[2]] * 3]
    tau = np.r_[[levels[3]] * 9, [levels[4]] * 9]
    blocks, rhs = [A / levels[0]], [-e / levels[0]]
    for i in range(n):
        S = np.zeros((6, P))
        S[np.arange(6), cols[i]] = w
        S[:, 12:m] = -w[:, None] * H[i]
        blocks.append(S)
        rhs.append(-w * es[i])
    F = np.zeros((nf, P))
    F[np.arange(nf), 12 + np.arange(nf)] = 1 / tau
    blocks.append(F)
    rhs.append(-f0 / tau)
    J, b = np.vstack(blocks), np.concatenate(rhs)
    direct = np.linalg.lstsq(J, b, rcond=None)[0]
    np.testing.assert_allclose(dz, direct[:m], atol=1e-10)
    r = J @ direct - b
    logdet_sigma = 2 * (len(e) * np.log(levels[0]) + 3 * n * np.log(levels[1] * levels[2])
                        + 9 * np.log(levels[3] * levels[4]))
    direct_ll = -0.5 * (r @ r + logdet_sigma + np.linalg.slogdet(J.T @ J)[1])
    assert ll == pytest.approx(direct_ll, rel=1e-9)
    # A station left out keeps the field.
    fold = rows.without_station(2)
    assert fold.field_e is rows.field_e and fold.coupling.shape == (n - 1, 6, m)


def test_the_field_levels_converge_to_the_simulated_ones():
    """Field entries drawn with known levels, seen through many stations' prior rows: the
    median of their REML estimates over eight draws is near the truth (nine entries per
    level: each estimate alone has a spread of about 1 / sqrt(18) = 24%)."""
    levels = np.array([0.4, 0.002, 0.3, 0.004, 0.5])
    est = []
    for seed in range(8):
        rng = np.random.default_rng([seed, 9])
        n = 30
        f_true = np.r_[rng.normal(0, levels[3], 9), rng.normal(0, levels[4], 9)]

        def reading_error(H, rng=rng, f_true=f_true):
            # Independent noise plus the field's share; at dz = 0 (the truth) the prior
            # residual is minus that error.
            noise = np.r_[rng.normal(0, levels[1], 3), rng.normal(0, levels[2], 3)]
            return -(noise + H @ f_true)

        e, A, sid, cols, es, H = field_rows(rng, n, levels, reading_error)
        rows = LinearisedRows.from_jacobian(e, A, np.ones(len(e)), sid, cols, es,
                                            [np.ones(6)] * n, [np.eye(6)] * n, [None] * n, H,
                                            np.zeros(18), 12)
        # The hyperprior (one row) at the truth: at 3x off it would hold a level measured on
        # nine entries about 30% high, as it should.
        est.append(estimate_levels(rows, levels * 2, levels, (True,) * 5, 1e-6, 1.0))
    np.testing.assert_allclose(np.median(est, axis=0), levels, rtol=0.3)


class _Captured(Exception):
    """Raised by the recorder below to stop the refinement at its first level search."""


def refine_rows(monkeypatch, stations, corner_sigma_px=None):
    """The rows, levels, figures, free mask and prior rows of the refinement's first level
    search on ``stations`` (the linearisation at its first MAP solution)."""
    import mmv.calibration.refine as refine

    def recorded(rows, current, figures, free, floor_px, prior_rows, *args):
        raise _Captured(rows, np.asarray(current, float), np.asarray(figures, float), free,
                        prior_rows)

    monkeypatch.setattr(refine, "estimate_levels", recorded)
    prior = JointPrior.from_platform(None, rotation_precision_deg=0.02,
                                     translation_precision_mm=0.1)
    with pytest.raises(_Captured) as got:
        refine.refine_hand_eye(stations, ARM_CAMERA, prior, reject=False,
                               corner_sigma_px=corner_sigma_px)
    return got.value.args


ARM_NOISE = dict(robot_noise=(0.02, 0.2), corner_noise_px=0.05, field=(0.01, 0.1))


@pytest.mark.parametrize("session", ["field", "no field", "eye-to-hand", "corners fixed"])
def test_the_gradient_is_the_likelihoods_derivative(monkeypatch, session):
    """The analytic gradient of the log-posterior (likelihood and hyperprior) in log sigma
    against central differences of its value, on the linearised rows of simulated arm
    sessions: eight stations with the error field (five levels); five, too few for the field
    (three); eye-to-hand's inverted readings, whose prior blocks are full (Huber weights
    below 1 among them); the corner noise given, not estimated (free mask). At the search's
    start and away from it, where every component is far from zero."""
    stations = arm_stations(5 if session == "no field" else 8, 3, **ARM_NOISE)
    if session == "eye-to-hand":
        stations = [dataclasses.replace(s, inverted_reading=True) for s in stations]
    rows, start, figures, free, prior_rows = refine_rows(
        monkeypatch, stations, 0.05 if session == "corners fixed" else None)
    assert len(start) == (3 if session == "no field" else 5)
    assert rows.field_e.size == (0 if session == "no field" else 18)
    assert free[0] == (session != "corners fixed")
    if session == "eye-to-hand":
        assert not np.allclose(rows.maps, np.eye(6)) and rows.prior_w.min() < 1

    def posterior(phi):
        return (restricted_log_likelihood(rows, np.exp(phi))[0]
                + _log_hyperprior(phi, figures, prior_rows))

    h = 1e-5
    for scale in (1.0, np.array([0.5, 2.0, 3.0, 0.3, 1.5])[:len(start)]):
        phi = np.log(start * scale)
        value, grad = restricted_log_likelihood_gradient(rows, np.exp(phi))
        assert value == pytest.approx(restricted_log_likelihood(rows, np.exp(phi))[0],
                                      rel=1e-13)
        grad = grad + _log_hyperprior_gradient(phi, figures, prior_rows)
        free_idx = np.flatnonzero(free)
        fd = np.array([(posterior(phi + h * e) - posterior(phi - h * e)) / (2 * h)
                       for e in np.eye(len(phi))[free_idx]])
        # Relative 1e-6; the absolute term is the differences' round-off (the value's noise,
        # about 1e-12 of 2000, over h) with a margin.
        np.testing.assert_allclose(grad[free_idx], fd, rtol=1e-6, atol=1e-6)
        assert np.abs(fd).min() > 1e-3


def test_the_search_ends_where_the_free_gradient_vanishes(monkeypatch):
    """With the corner noise fixed, the levels found are a stationary point of the
    log-posterior in the free levels (within the search's tolerance), and the fixed one is
    where it was, to the bit."""
    rows, start, figures, free, prior_rows = refine_rows(
        monkeypatch, arm_stations(8, 4, **ARM_NOISE), 0.05)
    found = estimate_levels(rows, start, figures, free, 1e-6, prior_rows)
    assert found[0] == start[0]
    _, grad = restricted_log_likelihood_gradient(rows, found)
    grad += _log_hyperprior_gradient(np.log(found), figures, prior_rows)
    _, at_start = restricted_log_likelihood_gradient(rows, start)
    at_start += _log_hyperprior_gradient(np.log(start), figures, prior_rows)
    assert np.abs(grad[1:]).max() < 1e-4 * np.abs(at_start[1:]).max()
