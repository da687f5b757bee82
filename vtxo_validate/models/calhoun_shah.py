"""``calhoun-shah``: the VTXO paper's eqs. 1-4 with a Keplerian leader (the
harness's default model; vtxo_validate.orbital.linear)."""

import numpy as np

from vtxo_validate.orbital.linear import free_drift_rho, propagate_linear


class CalhounShah:
    name = "calhoun-shah"
    #: rho(t) is linear in the initial relative state: its covariance map is
    #: exact by superposition (vtxo_validate.pipeline.covariance.linear_map).
    linear_in_initial_state = True
    description = "the paper's eqs. 1-4: inertial-frame linearization about a Keplerian leader"
    source = "VTXO paper, eqs. 1-4 (after Calhoun and Shah, 2012)"
    supports_control = True
    options = {}

    def propagate(self, batch):
        controlled = batch.controlled
        any_ctl = bool(np.any(controlled))
        if not any_ctl:
            return free_drift_rho(batch.leader0, batch.sep0, batch.relv0, batch.t, batch.mu, batch.n)
        delta0 = np.concatenate([np.zeros_like(batch.sep0), batch.relv0], axis=1)
        delta = propagate_linear(batch.leader0, batch.sep0, delta0, batch.t, batch.mu, n_eval=batch.n,
                                 kp=batch.kp if any_ctl else None, kd=batch.kd if any_ctl else None,
                                 velocity=False)
        return batch.sep0[:, None, :] + delta[..., 0:3]
