"""The diagnosis's linearised CV (QR-compressed folds, robust weights, prior rows) equals plain
least squares written out here, fold by fold."""
import numpy as np
import pytest

from manipcal.diagnosis.search import Linearised, cv_folds, robust_weights


def plain_cv(r0, J, folds, cols, w, x, sigma, scale, score):
    """The reference: per fold, lstsq on the weighted training rows stacked with the prior rows
    ``scale * (x + dx) / sigma``; mean held-out distance over the scored poses."""
    errs = np.full(len(r0), np.nan)
    for f in np.unique(folds):
        tr, te = folds != f, folds == f
        A = (J[tr][:, :, cols] * w[tr][:, None, None]).reshape(-1, len(cols))
        b = -(r0[tr] * w[tr][:, None]).ravel()
        s = sigma[cols]
        on = np.isfinite(s)
        D = np.zeros((on.sum(), len(cols)))
        D[np.arange(on.sum()), np.flatnonzero(on)] = scale / s[on]
        A, b = np.vstack([A, D]), np.concatenate([b, -scale / s[on] * x[cols][on]])
        dx = np.linalg.lstsq(A, b, rcond=None)[0]
        errs[te] = np.linalg.norm((r0[te] + J[te][:, :, cols] @ dx)[:, :3], axis=1)
    return float(np.mean(errs[score]))


@pytest.mark.parametrize("n_poses, P", [(200, 40), (30, 200)])   # more rows than columns, and fewer (180 < 200)
def test_compressed_cv_equals_plain_least_squares(n_poses, P):
    rng = np.random.default_rng(2)
    # columns of very different sizes (m, rad, rad/(N m) ~ 1e2) and two nearly collinear ones
    J = rng.normal(size=(n_poses, 6, P)) * np.logspace(-3, 2, P)
    J[:, :, 1] = J[:, :, 0] * 1e3 + 1e-6 * rng.normal(size=(n_poses, 6))
    r0 = rng.normal(size=(n_poses, 6)) * 1e-3
    folds = cv_folds(n_poses, 5, block=5, seed=1)
    w = rng.uniform(0.2, 1.0, n_poses)
    w[:3] = 0.0                                    # three flagged outliers: out of fits and scores
    x = rng.normal(size=P) * 1e-3
    sigma = np.where(np.arange(P) % 3 == 0, np.inf, np.logspace(-3, 1, P))   # every third without a prior
    score = w > 0
    for scale in (0.0, 1e-3):
        lin = Linearised(r0, J, folds, x=x, sigma=sigma, scale=scale, row_weight=w, score=score)
        for cols in (np.arange(10), np.array([0, 1, 5, 7]), np.arange(P)[::3]):
            # the same least squares through an orthogonal transform: round-off only (the CV is
            # ~1e-3 m; the collinear pair's conditioning ~1e9 costs digits, so a relative 1e-6)
            ref = plain_cv(r0, J, folds, cols, w, x, sigma, scale, score)
            assert lin.cv(cols) == pytest.approx(ref, rel=1e-6)
            # the region folds take the same path with another fold vector
            regions = np.arange(n_poses) % 4
            lin_r = Linearised(r0, J, folds, regions=regions, x=x, sigma=sigma, scale=scale, row_weight=w, score=score)
            assert lin_r.cv(cols, "region") == pytest.approx(plain_cv(r0, J, regions, cols, w, x, sigma, scale, score),
                                                             rel=1e-6)


def test_without_shares_triangles_and_equals_a_fresh_problem():
    rng = np.random.default_rng(3)
    n, P = 120, 30
    J = rng.normal(size=(n, 3, P))
    r0 = rng.normal(size=(n, 3)) * 1e-3
    x = rng.normal(size=P) * 1e-3
    sigma = np.full(P, 1e-2)
    folds = cv_folds(n, 5, block=5, seed=0)
    lin = Linearised(r0, J, folds, x=x, sigma=sigma, scale=1e-3)
    cols = np.arange(P)
    lin.cv(cols)                                  # fills the shared triangle cache
    idx = np.array([4, 9, 11])
    rest = np.setdiff1d(cols, idx)
    dropped = lin.without(idx, x[idx])
    x0 = x.copy()
    x0[idx] = 0.0
    fresh = Linearised(r0 - J[:, :, idx] @ x[idx], J, folds, x=x0, sigma=sigma, scale=1e-3)
    # the shifted residual lies in the span of [J r0]: exact up to round-off (CV ~1e-3 m)
    assert dropped.cv(rest) == pytest.approx(fresh.cv(rest), rel=1e-9)
    assert dropped.rss(rest) == pytest.approx(fresh.rss(rest), rel=1e-9)


def test_robust_weights_flag_gross_errors_only():
    rng = np.random.default_rng(4)
    sigma = 1e-5
    d = np.linalg.norm(rng.normal(0.0, sigma, (2000, 3)), axis=1)
    d[:20] += 5e-3                                  # 5 mm gross errors, 500 sigma
    w, outlier, s = robust_weights(d)
    assert outlier[:20].all()
    # a good pose beyond 5 sigma has probability 1.5e-5: none of 1980 expected (P(any) = 3 %)
    assert not outlier[20:].any()
    # the MAD scale: sigma within 5 % (the median of 2000 chi-3 draws has ~2 % relative sd)
    assert s == pytest.approx(sigma, rel=0.05)
    assert np.all(w[:20] == 0.0) and np.all(w[20:] > 0.5)


def test_robust_weights_with_rows_per_pose():
    """Distances of poses with 1, 3 or 12 rows (a plane contact, a point, 4 markers): sigma is the
    per-row noise and a Gaussian pose is rarely flagged, whatever its row count."""
    rng = np.random.default_rng(3)
    dims = rng.choice([1, 3, 12], size=3000)
    sigma = 1e-5
    d = np.array([np.linalg.norm(rng.normal(0, sigma, k)) for k in dims])
    w, outlier, s = robust_weights(d, dims=dims)
    # the median of 3000 ratios: +-3 % (1.25 / sqrt(n) relative for a median)
    assert abs(s / sigma - 1) < 0.05, s / sigma
    # flag threshold: 5 sigma of a 3-D distance, tail 1.5e-5 for any row count
    assert outlier.sum() <= 2, outlier.sum()
    d3 = np.array([np.linalg.norm(rng.normal(0, sigma, 3)) for _ in range(50)])
    w3, _, s3 = robust_weights(d3)
    w3d, _, s3d = robust_weights(d3, dims=np.full(50, 3))
    assert np.allclose(w3, w3d, rtol=1e-9) and np.isclose(s3, s3d, rtol=1e-9)   # the 3-D case unchanged


def test_observation_scores_and_rows_of_every_fit():
    """Padded poses scored per observation, with rows held in every fit (a gauge, a known
    distance: ``extra``), equal plain least squares written out: per fold, lstsq on the training
    rows stacked with the extra rows; the mean distance of each held-out observation. Dropping a
    block (``without``) moves the extra rows' residual with it."""
    rng = np.random.default_rng(5)
    n, K, P = 60, 4, 12
    J = rng.normal(size=(n, K, P))
    r0 = rng.normal(size=(n, K)) * 1e-3
    # pose i: 1 or 4 rows (a plane contact; a socket contact and a marker...), the rest padding
    rows = rng.choice([1, 4], size=n)
    pad = np.arange(K)[None, :] >= rows[:, None]
    J[pad], r0[pad] = 0.0, 0.0
    obs = np.full((n, K), -1)
    k = 0
    for i in range(n):   # a 4-row pose: one observation of 3 rows and one of 1
        groups = [[0]] if rows[i] == 1 else [[0, 1, 2], [3]]
        for g in groups:
            obs[i, g] = k
            k += 1
    A, b = rng.normal(size=(2, P)), rng.normal(size=2) * 1e-4
    folds = cv_folds(n, 5, block=5, seed=1)
    lin = Linearised(r0, J, folds, obs=obs, extra=(A, b))
    cols = np.arange(P - 2)

    def plain(r0, b, cols):
        sq = np.zeros(k)
        for f in np.unique(folds):
            tr, te = folds != f, folds == f
            M = np.vstack([J[tr][:, :, cols].reshape(-1, len(cols)), A[:, cols]])
            dx = np.linalg.lstsq(M, -np.concatenate([r0[tr].ravel(), b]), rcond=None)[0]
            res = r0[te] + J[te][:, :, cols] @ dx
            o = obs[te]
            np.add.at(sq, o[o >= 0], res[o >= 0] ** 2)
        return float(np.mean(np.sqrt(sq)))

    # round-off of two least-squares routes on ~1e-3 residuals: 1e-9 relative
    assert lin.cv(cols) == pytest.approx(plain(r0, b, cols), rel=1e-9)
    idx = np.array([1, 5])
    rest = np.setdiff1d(cols, idx)
    x_idx = np.array([2e-3, -1e-3])
    shifted = plain(r0 - J[:, :, idx] @ x_idx, b - A[:, idx] @ x_idx, rest)
    assert lin.without(idx, x_idx).cv(rest) == pytest.approx(shifted, rel=1e-9)


def test_displacement_rms_is_per_measured_point():
    """``largest_mm`` / ``size_mm`` of a finding: how far a parameter moves *the measured point*.
    A pose's weighted orientation rows and the number of markers it carries must not enter
    (they made a pose of 4 markers count as one point twice as far)."""
    rng = np.random.default_rng(0)
    N, P = 30, 2
    folds = np.arange(N) % 5
    # tracker with orientations: K = 6, the parameter moves the point by 1 mm along a random
    # unit direction and the (weighted) orientation rows by 5 mm equivalents
    u = rng.normal(size=(N, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    J = np.zeros((N, 6, P))
    J[:, :3, 0] = 1e-3 * u
    J[:, 3:, 0] = 5e-3
    lin = Linearised(np.zeros((N, 6)), J, folds)
    assert abs(lin.displacement_rms([0], [1.0]) - 1e-3) < 1e-15    # exact: unit vectors x 1 mm
    # 4 markers per pose (K = 12), each moved by 1 mm; one pose sees only 2 (padding rows)
    J = np.zeros((N, 12, P))
    obs = np.arange(N * 12).reshape(N, 12) // 3
    for k in range(4):
        J[:, 3 * k: 3 * k + 3, 0] = 1e-3 * u
    J[0, 6:, 0] = 0.0
    obs[0, 6:] = -1
    lin = Linearised(np.zeros((N, 12)), J, folds, obs=obs)
    assert abs(lin.displacement_rms([0], [1.0]) - 1e-3) < 1e-15
