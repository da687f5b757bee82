"""The truth's one error for its user: a backend whose installation cannot
run (GMAT that fails, or answers what is not its answer). The harness turns
it into an input error (exit 2): the fix is in the user's environment, not
in the code."""


class BackendError(RuntimeError):
    """A real-environment backend that cannot run here; the message names
    the setting to fix (e.g. ``VTXO_GMAT_PYTHON``) and what the backend said."""
