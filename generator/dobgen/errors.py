"""Exceptions with specific, user-facing messages.  The CLI maps each to an exit code.

Exit codes (each means one thing; the "Exit codes" table of docs/cli.md is this one):

== =============================================================================
0  success
1  internal error (a bug in dobgen: please report it with ``--verbose`` output)
2  usage error: a bad command-line option or argument (click, option validation), or a missing extra
3  design error: the design cannot be completed (infeasible, unstable, unmet target)
4  codegen error: the design (or its design.json) cannot be turned into C in the requested form
5  verification failed or could not run: test/PIL/SIL mismatch, build failure, missing host tool
6  SIL fault injection: the injected faults were detected (the expected outcome)
7  SIL fault injection: the injected faults went undetected
8  spec error: the TOML spec is malformed or inconsistent (a bad design.json: 4)
9  output error: the output directory is refused (user files) or cannot be written
10 ``design --strict``: the design was written, but a certificate check failed or is not
   established, or an outer-loop target is missed on the loop that runs
== =============================================================================
"""

from __future__ import annotations

__all__ = [
    "EXIT_OK",
    "EXIT_INTERNAL",
    "EXIT_USAGE",
    "EXIT_DESIGN",
    "EXIT_CODEGEN",
    "EXIT_VERIFICATION",
    "EXIT_FAULTS_DETECTED",
    "EXIT_FAULTS_UNDETECTED",
    "EXIT_SPEC",
    "EXIT_OUTPUT",
    "EXIT_STRICT",
    "EXIT_CODES",
    "DobgenError",
    "SpecError",
    "DesignError",
    "CodegenError",
    "VerificationError",
    "UsageError",
    "OutputError",
    "MissingExtra",
]

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_DESIGN = 3
EXIT_CODEGEN = 4
EXIT_VERIFICATION = 5
EXIT_FAULTS_DETECTED = 6
EXIT_FAULTS_UNDETECTED = 7
EXIT_SPEC = 8
EXIT_OUTPUT = 9
EXIT_STRICT = 10

EXIT_CODES = {
    EXIT_OK: "success",
    EXIT_INTERNAL: "internal error (a bug in dobgen; re-run with --verbose and report it)",
    EXIT_USAGE: "usage error: bad command-line option or argument, or a missing optional extra",
    EXIT_DESIGN: "design error: the design cannot be completed",
    EXIT_CODEGEN: "codegen error: the design cannot be turned into C in the requested form",
    EXIT_VERIFICATION: (
        "verification failed or could not run (mismatch, build failure, missing host tool)"
    ),
    EXIT_FAULTS_DETECTED: "SIL fault injection: the injected faults were detected",
    EXIT_FAULTS_UNDETECTED: "SIL fault injection: the injected faults went undetected",
    EXIT_SPEC: "spec error: the TOML spec is malformed or inconsistent",
    EXIT_OUTPUT: "output error: the output directory is refused or cannot be written",
    EXIT_STRICT: "design --strict: a certificate check failed or is not established, or an "
    "outer-loop target is missed on the loop that runs",
}


class DobgenError(Exception):
    """Base class: every error the CLI reports without a traceback."""

    exit_code = EXIT_INTERNAL


class SpecError(DobgenError):
    """The design spec is malformed or inconsistent; names the key path.

    ``errors`` lists every (path, message) found in one pass (``path`` and ``message`` are the
    first of them).
    """

    exit_code = EXIT_SPEC

    def __init__(self, path: str, message: str, errors: list[tuple[str, str]] | None = None):
        self.path = path
        self.message = message
        self.errors = list(errors) if errors else [(path, message)]
        if len(self.errors) == 1:
            super().__init__(f"spec error at {path}: {message}")
        else:
            super().__init__(
                f"{len(self.errors)} spec errors:\n"
                + "\n".join(f"  at {p}: {m}" for p, m in self.errors)
            )

    @classmethod
    def joined(cls, found: list[SpecError]) -> SpecError:
        """One error holding every error of ``found`` (its path and message: the first's)."""
        errors = [pair for e in found for pair in e.errors]
        return cls(errors[0][0], errors[0][1], errors)


class DesignError(DobgenError):
    """The design cannot be completed (infeasible LMI, unstable loop, unmet target)."""

    exit_code = EXIT_DESIGN


class CodegenError(DobgenError):
    """The design cannot be turned into C in the requested form."""

    exit_code = EXIT_CODEGEN


class VerificationError(DobgenError):
    """A host verification (build, test, SIL, PIL) failed or mismatched."""

    exit_code = EXIT_VERIFICATION


class UsageError(DobgenError):
    """A command-line option has a value dobgen cannot use (checked before any work)."""

    exit_code = EXIT_USAGE

    def __init__(self, option: str, message: str):
        self.option = option
        self.message = message
        super().__init__(message if message.startswith(option) else f"{option}: {message}")


class OutputError(DobgenError):
    """The output directory is refused (it holds files dobgen did not write) or is not writable."""

    exit_code = EXIT_OUTPUT


class MissingExtra(DobgenError):
    """A feature needs an optional dependency that is not installed; names the extra to install."""

    exit_code = EXIT_USAGE

    def __init__(self, feature: str, module: str, extra: str):
        self.feature, self.module, self.extra = feature, module, extra
        super().__init__(
            f"{feature} need {module}, which is not installed: pip install 'dobgen[{extra}]'"
        )
