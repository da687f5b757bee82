"""A user's model, found by vtxo-validate through the entry point
``vtxo_validate.models`` once this package is installed: the "rigid
formation" (rho stays at its initial value, drifting at its initial
relative velocity), the crudest model a team might gate against."""


class RigidFormation:
    name = "rigid"
    description = "rho(t) = rho(0) + t rho_dot(0): no dynamics"
    source = "tests/example_model (the example user model)"
    supports_control = True
    options = {"scale": 1.0}

    def propagate(self, batch, scale=1.0):
        rho = batch.sep0[:, None, :] + scale * batch.t[..., None] * batch.relv0[:, None, :]
        return batch.mask_padding(rho)
