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


class RegistryError(UserError):
    """Every problem found in a set of case files, one line each."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))
