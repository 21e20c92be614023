"""Command line: ``dobgen design``, ``codegen``, ``test``, ``pil``, ``sil`` and the others.

Each command body runs through :func:`dobgen.app.command.run`: options are checked before any
work, progress is shown, threads are pinned, warnings are summarized and every error maps to one
exit code (:mod:`dobgen.errors`).  ``group`` holds the ``dobgen`` group; ``design`` and
``verify`` (and ``multi``: ``codegen-multi``) register their commands on it when imported
here; ``prove`` comes from :mod:`dobgen.verify.prove_cli`.  Modules load inside the commands,
for start-up time.
"""

from dobgen.app.command import common_options, run
from dobgen.cli import design, multi, verify
from dobgen.cli.group import main
from dobgen.verify.prove_cli import prove_command

main.add_command(prove_command)

__all__ = ["main", "common_options", "run", "design", "multi", "verify"]
