import contextlib
import io
import os

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

# Brax prints one line per optional GPU backend it cannot import; keep test output readable.
with contextlib.redirect_stdout(io.StringIO()):
    import brax.envs  # noqa: F401
