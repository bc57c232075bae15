"""Shared fixtures."""
import contextlib
import io

import pytest

from jsph import cli


def _jsph_run(*args) -> tuple[int, str]:
    """``jsph run ARGS`` in this process: (exit code, stderr); stdout is dropped."""
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(["run", *args])
    return code, stderr.getvalue()


@pytest.fixture(scope="session")
def jsph_run():
    """The ``jsph run`` command line called in-process (session-scoped, so hypothesis tests
    may use it)."""
    return _jsph_run
