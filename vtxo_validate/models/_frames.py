"""The leader's local frames along its Keplerian orbit, shared by the
LVLH-frame models (HCW, Yamanaka-Ankersen)."""

import numpy as np

from vtxo_validate.model.kepler import kepler_states


def leader_states(batch):
    """(N, T, 6) Keplerian leader on the grid, t = 0 included as given."""
    return kepler_states(batch.leader0, batch.t, batch.mu)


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


def from_frame(C, rho_f):
    """Relative position from the rotating frame C back to ECI."""
    return np.einsum("...ji,...j->...i", C, rho_f)
