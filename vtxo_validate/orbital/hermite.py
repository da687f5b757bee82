"""Quintic Hermite interpolation on panels, for dense outputs of a few
hundred knots a case: the polynomial's coefficients in s = (x - x0) / h per
panel, gathered onto the samples case by case (the gathered rows stay in
cache) and summed by Horner's rule.

The harness's one quintic Hermite: the Kepler start on dense grids
(:func:`vtxo_validate.orbital.kepler.anomaly_guess`), the second-order
model's output, and the controlled linear model's dense output (values and
derivative) all use it."""

import numpy as np


def quintic_on_panels(knots, panels, p, v, a, x, derivative=False):
    """The quintic through values p, first derivatives v and second
    derivatives a (N, K, d) at knots (N, K), nondecreasing, evaluated at
    x (N, T): (N, d, T); with ``derivative``, also its derivative in x,
    ((N, d, T), (N, d, T)).

    Case i uses its first ``panels[i]`` panels only; knots past them are
    padding and never read, so a case's values never depend on the batch.
    s is held to [0, 1]: outside its knots a case takes its end values, and
    a zero-length panel its start value.
    """
    N, T = x.shape
    d = p.shape[-1]
    h = np.diff(knots, axis=1)[..., None]                                  # (N, K-1, 1)
    P0, V0, A0 = p[:, :-1], h * v[:, :-1], h * h * a[:, :-1]
    P1, V1, A1 = p[:, 1:], h * v[:, 1:], h * h * a[:, 1:]
    poly = np.concatenate([
        -6.0 * P0 - 3.0 * V0 - 0.5 * A0 + 6.0 * P1 - 3.0 * V1 + 0.5 * A1,
        15.0 * P0 + 8.0 * V0 + 1.5 * A0 - 15.0 * P1 + 7.0 * V1 - A1,
        -10.0 * P0 - 6.0 * V0 - 1.5 * A0 + 10.0 * P1 - 4.0 * V1 + 0.5 * A1,
        0.5 * A0, V0, P0], axis=-1)                                        # c5 ... c0, (N, K-1, 6d)
    coef = np.concatenate([knots[:, :-1, None], 1.0 / np.where(h > 0.0, h, 1.0), poly], axis=-1)
    coef = np.ascontiguousarray(np.moveaxis(coef, -1, 1))                 # (N, 2 + 6d, K-1): x0, 1/h, c5 ... c0
    out = np.empty((N, d, T))
    dout = np.empty((N, d, T)) if derivative else None
    for i in range(N):
        k = np.clip(np.searchsorted(knots[i, :panels[i] + 1], x[i], side="right") - 1, 0, panels[i] - 1)
        c = np.take(coef[i], k, axis=1)                                    # (2 + 6d, T)
        s = np.clip((x[i] - c[0]) * c[1], 0.0, 1.0)
        o = out[i]
        np.multiply(c[2:2 + d], s, out=o)
        for j in range(2 + d, 2 + 5 * d, d):
            o += c[j:j + d]
            o *= s
        o += c[2 + 5 * d:2 + 6 * d]
        if derivative:  # d/dx = (1/h) (5 c5 s^4 + 4 c4 s^3 + 3 c3 s^2 + 2 c2 s + c1), by Horner's rule
            q = dout[i]
            np.multiply(c[2:2 + d], 5.0 * s, out=q)
            for j, m in zip(range(2 + d, 2 + 4 * d, d), (4.0, 3.0, 2.0)):
                q += m * c[j:j + d]
                q *= s
            q += c[2 + 4 * d:2 + 5 * d]
            q *= c[1]
    return (out, dout) if derivative else out
