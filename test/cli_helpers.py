"""Run a ``dmpc-pitch`` verb in the test's own process (no interpreter start-up per call)."""

import contextlib
import io
import types


def run_cli(*args) -> types.SimpleNamespace:
    """``dmpc-pitch ARGS`` here: ``returncode``, ``stdout``, ``stderr``. The verbs print their
    one-line errors themselves; an exception they do not catch fails the test with its
    traceback, which is what such a test must see."""
    from dmpc_pitch.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return types.SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())
