"""The clfarm CLI run inside the test process (typer's CliRunner) instead of as a subprocess.

For tests of the CLI's own logic (its arguments, messages, exit codes, what it asks the farm):
a `python -m service.cli` start-up costs seconds on a loaded 2-core machine, the in-process run
almost nothing. Tests of process behaviour (`clfarm up`, the temporary farm of `clfarm render`,
signals) keep running the real command as a subprocess.

The run sees none of this process's ``CLFARM_*`` variables (as the subprocesses' ``clean_env``),
only those passed in ``env``; an uncaught exception is not printed as a traceback here but kept
in ``result.exception``, which `assert_no_crash` checks.
"""

from __future__ import annotations

import os

from click.testing import Result
from typer.testing import CliRunner


def clfarm_in_process(*args: object, env: dict[str, str] | None = None) -> Result:
    """`clfarm ARGS...` in this process; ``result.exit_code``, ``.stdout`` and ``.stderr`` as a subprocess's."""
    from service.cli import app

    cleared: dict[str, str | None] = {k: None for k in os.environ if k.startswith("CLFARM_")}
    result = CliRunner().invoke(app, [str(a) for a in args], env={**cleared, **(env or {})})
    assert_no_crash(result)
    return result


def assert_no_crash(result: Result) -> None:
    """The command ended by its own exit code, not an exception (which a user would see as a traceback)."""
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise AssertionError(f"the CLI crashed: {result.exception!r}\n{result.stdout}\n{result.stderr}") from result.exception
