"""The harness's errors for bad input. Each message names the file or flag,
the key and the fix; the CLI prints it on one line (a registry error, one
line per problem) and exits 2. Anything else that escapes is a bug (exit 3).
"""


class UserError(ValueError):
    """Bad input from the user: a case file, an argument, a run directory."""


class InputError(UserError):
    """A bad argument of the API or the CLI, or work beyond a stated limit."""


class RunError(UserError):
    """A run directory that cannot be used: the message says what and how to fix it."""


class ModelError(UserError):
    """A model under test that raised, exited, or returned what is not rho:
    the model author's error, not the harness's. ``trace`` is the model's
    own traceback, which the CLI prints under the one-line message."""

    def __init__(self, message, trace=""):
        super().__init__(message)
        self.trace = trace

    def __reduce__(self):  # crosses process pools and Dask intact
        return (type(self), (str(self), self.trace))


class RegistryError(UserError):
    """Every problem found in a set of case files, one line each."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))
