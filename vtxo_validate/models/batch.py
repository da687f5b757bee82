"""What a model receives: a batch of resolved cases as arrays with a
leading case axis (km, km/s, s)."""

import dataclasses

import numpy as np


@dataclasses.dataclass
class ModelBatch:
    """A batch of N cases on padded time grids (T samples; case i uses its
    first ``n[i]``).

    leader0 (N, 6): the LeaderSat's ECI state at t = 0; sep0 (N, 3) and
    relv0 (N, 3): the follower-minus-leader position and velocity at t = 0
    (also R_ref, fixed in ECI, of a controlled case); t (N, T), n (N,);
    mu (N,) km^3/s^2; kp, kd (N, 3, 3) gains (zero for free drift);
    leader_truth (N, T, 6) or None: the truth's own leader on the grid, for
    models that follow the perturbed leader; epochs: each case's ISO 8601
    UTC epoch, or None for a case without one (the encke truth), or () when
    the batch was built without them.
    """

    leader0: np.ndarray
    sep0: np.ndarray
    relv0: np.ndarray
    t: np.ndarray
    n: np.ndarray
    mu: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    leader_truth: np.ndarray | None = None
    case_ids: tuple = ()
    epochs: tuple = ()

    def __post_init__(self):
        self.leader0 = np.atleast_2d(np.asarray(self.leader0, dtype=float))
        N = len(self.leader0)
        self.t = np.atleast_2d(np.asarray(self.t, dtype=float))
        self.n = np.full(N, self.t.shape[1]) if self.n is None else np.asarray(self.n, dtype=int)
        self.sep0 = np.broadcast_to(np.asarray(self.sep0, dtype=float), (N, 3))
        self.relv0 = np.broadcast_to(np.asarray(self.relv0, dtype=float), (N, 3))
        self.mu = np.broadcast_to(np.asarray(self.mu, dtype=float), (N,))
        z = np.zeros((N, 3, 3))
        self.kp = z if self.kp is None else np.broadcast_to(np.asarray(self.kp, dtype=float), (N, 3, 3))
        self.kd = z if self.kd is None else np.broadcast_to(np.asarray(self.kd, dtype=float), (N, 3, 3))

    def __len__(self):
        return len(self.leader0)

    @property
    def controlled(self):
        """(N,) bool: cases with gains."""
        return np.any(self.kp != 0, axis=(1, 2)) | np.any(self.kd != 0, axis=(1, 2))

    def mask_padding(self, rho):
        """rho with NaN past each case's samples (in place)."""
        k = np.arange(self.t.shape[1])[None, :] >= self.n[:, None]
        rho[k] = np.nan
        return rho
