"""The leader's local frames along its Keplerian orbit, shared by the
LVLH-frame models (HCW, Yamanaka-Ankersen)."""

import numpy as np


def hill_axes(state):
    """Rows x (radial out), y (along-track), z (orbit normal) of the Hill
    frame of states (..., 6): (..., 3, 3), and the frame's angular velocity
    h / r^2 in ECI (..., 3)."""
    r, v = state[..., :3], state[..., 3:]
    h = np.cross(r, v)
    x = r / np.linalg.norm(r, axis=-1, keepdims=True)
    z = h / np.linalg.norm(h, axis=-1, keepdims=True)
    y = np.cross(z, x)
    omega = h / np.sum(r * r, axis=-1, keepdims=True)
    return np.stack([x, y, z], axis=-2), omega


def to_frame(C, omega, rho, rho_dot):
    """Relative state (ECI) into the rotating frame C (rows): position C rho,
    velocity C (rho_dot - omega x rho)."""
    return (np.einsum("...ij,...j->...i", C, rho),
            np.einsum("...ij,...j->...i", C, rho_dot - np.cross(omega, rho)))


class Orbit:
    """The leader's Keplerian orbit on the grid by its true anomaly alone:
    Kepler's equation per sample (no state vectors), the perifocal axes P,
    Q, h (fixed on a Keplerian orbit) and theta(t), continuous and
    increasing. For a circular orbit theta is measured from the initial
    radius. Gives the local frames analytically: r^ = cos th P + sin th Q,
    along-track = -sin th P + cos th Q."""

    def __init__(self, batch):
        from vtxo_validate.orbital.brouwer import center
        from vtxo_validate.orbital.kepler import anomaly_constants, anomaly_guess, kepler_increment
        x0, mu = batch.leader0, batch.mu
        r, v = x0[:, :3], x0[:, 3:]
        rn = np.linalg.norm(r, axis=1)
        h = np.cross(r, v)
        self.h = h / np.linalg.norm(h, axis=1)[:, None]
        evec = ((np.sum(v * v, axis=1) - mu / rn)[:, None] * r - np.sum(r * v, axis=1)[:, None] * v) / mu[:, None]
        self.e = np.linalg.norm(evec, axis=1)
        circ = self.e <= 1e-12
        self.P = np.where(circ[:, None], r / rn[:, None], evec / np.where(circ, 1.0, self.e)[:, None])
        self.Q = np.cross(self.h, self.P)
        self.p = np.sum(h * h, axis=1) / mu
        self.k2 = np.sqrt(mu / self.p ** 3)
        ac = anomaly_constants(x0, mu)
        M = ac.n[:, None] * batch.t
        dE = kepler_increment(M, ac.esinE0[:, None], ac.ecosE0[:, None],
                              start=anomaly_guess(M, ac.esinE0, ac.ecosE0))
        E = np.arctan2(ac.esinE0, ac.ecosE0)[:, None] + dE
        # theta(E) = E + 2 atan(beta sin E / (1 - beta cos E)): continuous in E.
        self.theta = E + center(E, self.e[:, None])
        self.theta0 = np.arctan2(np.sum(r * self.Q, axis=1), np.sum(r * self.P, axis=1))
        if np.any(circ):  # E is measured from the apse; on a circle from r0, where theta0 = 0
            self.theta[circ] = self.theta[circ] - self.theta[circ, :1] + self.theta0[circ, None]

    def radial(self):
        c, s = np.cos(self.theta)[..., None], np.sin(self.theta)[..., None]
        return c * self.P[:, None] + s * self.Q[:, None]

    def along(self):
        c, s = np.cos(self.theta)[..., None], np.sin(self.theta)[..., None]
        return -s * self.P[:, None] + c * self.Q[:, None]
