"""Exceptions with specific, user-facing messages.  The CLI maps each to an exit code."""


class DobgenError(Exception):
    """Base class: every error the CLI reports without a traceback."""

    exit_code = 1


class SpecError(DobgenError):
    """The design spec is malformed or inconsistent; names the key path."""

    exit_code = 2

    def __init__(self, path: str, message: str):
        self.path = path
        self.message = message
        super().__init__(f"spec error at {path}: {message}")


class DesignError(DobgenError):
    """The design cannot be completed (infeasible LMI, unstable loop, unmet target)."""

    exit_code = 3


class CodegenError(DobgenError):
    """The design cannot be turned into C in the requested form."""

    exit_code = 4


class VerificationError(DobgenError):
    """A host verification (build, test, SIL, PIL) failed or mismatched."""

    exit_code = 5
