"""The ``adacov`` command's guard: a known failure ends a tool in one line and an exit code.

Known failures are the ones a working tool meets in the field: an ``OSError`` (a full disk, a
refused connection, a missing file, a serial port that went away), a zenoh error (a session that
cannot open, a router lost mid-command), a ``ConfigError`` and Ctrl-C. Anything else is a bug and
keeps its traceback. The job's own outcome is decided by the tool (``fleet``: every addressed
robot confirmed); this guard only turns what would be a traceback into ``adacov NAME: <what>``.
"""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Callable

EXIT_FAILED, EXIT_CONFIG, EXIT_INTERRUPTED, EXIT_PIPE = 1, 2, 130, 141


def describe_os_error(exc: OSError) -> str:
    """``No space left on device (ENOSPC): runs/x/trace.npz`` from any OSError."""
    what = exc.strerror or str(exc) or type(exc).__name__
    code = errno.errorcode.get(exc.errno or -1)
    text = f"{what} ({code})" if code and code not in what else what
    return f"{text}: {exc.filename}" if exc.filename else text


def one_line(text: str) -> str:
    from adacov.runtime.config_errors import one_line as fold

    return fold(text)


def known_failure(exc: BaseException) -> tuple[int, str] | None:
    """(exit code, message) for a known failure, None for a bug."""
    from adacov.runtime.config_errors import ConfigError

    if isinstance(exc, ConfigError):
        return EXIT_CONFIG, f"config error: {exc}"
    if isinstance(exc, OSError):
        return EXIT_FAILED, describe_os_error(exc)
    zenoh = sys.modules.get("zenoh")  # only a tool that imported zenoh can fail with its error
    if zenoh is not None and isinstance(exc, zenoh.ZError):
        from adacov.runtime.zenoh_config import zenoh_error_text

        return EXIT_FAILED, f"zenoh: {zenoh_error_text(exc)}"
    return None


def guarded(name: str, run: Callable[[], int | None]) -> int:
    """``run()``'s exit code; a known failure printed as one line instead of a traceback."""
    try:
        return int(run() or 0)
    except BrokenPipeError:
        # `adacov ... | head`: the reader went away; say nothing more and exit like a Unix tool.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_PIPE
    except KeyboardInterrupt:
        print(f"adacov {name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        known = known_failure(exc)
        if known is None:
            raise
        code, message = known
        prefix = "" if code == EXIT_CONFIG else f"adacov {name}: "
        print(prefix + one_line(message), file=sys.stderr)
        return code
