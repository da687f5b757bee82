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


def batch_of(cases, t=None, n=None, leader_truth=None):
    """A :class:`ModelBatch` of resolved cases (anything with a Case's
    fields): their initial states, mu, gains, ids and epochs, on the grids
    ``t`` (N, T) with ``n`` real samples each, or on t = 0 alone (what a
    model's ``case_problems`` sees at load)."""
    N = len(cases)
    return ModelBatch(
        leader0=np.array([c.leader_state0_km_kms for c in cases]),
        sep0=np.array([c.separation_km for c in cases]),
        relv0=np.array([c.relative_velocity_km_s for c in cases]),
        t=np.zeros((N, 1)) if t is None else t, n=n, mu=np.array([c.mu_km3_s2 for c in cases]),
        kp=np.array([np.reshape(c.kp_s2, (3, 3)) for c in cases]),
        kd=np.array([np.reshape(c.kd_s, (3, 3)) for c in cases]),
        leader_truth=leader_truth, case_ids=tuple(c.case_id for c in cases),
        epochs=tuple(c.epoch_utc for c in cases))
