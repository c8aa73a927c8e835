"""Errors raised by limbtrack.

Every error a user can cause derives from :class:`LimbtrackError`. Subclasses carry the
offending value and, where there is a finite set of valid choices, list them, so that one
line of text tells the user what is wrong and what would be valid. The command-line tool
prints that line on stderr and exits non-zero, without a traceback.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import warnings
from collections.abc import Iterator, Sequence


def _listing(names: Sequence[str], limit: int = 40) -> str:
    names = sorted(names)
    if not names:
        return "(none)"
    if len(names) > limit:
        return ", ".join(names[:limit]) + f", ... ({len(names) - limit} more)"
    return ", ".join(names)


class LimbtrackError(Exception):
    """Base class of every error limbtrack raises for a user's mistake."""


class URDFError(LimbtrackError):
    """The URDF could not be found or parsed."""


class URDFDefect(URDFError):
    """A URDF that is XML but not a kinematic tree limbtrack can read (see
    :mod:`limbtrack.urdf_checks`).

    Attributes:
        source: the file, or "the URDF text".
        element: the joint or link at fault, as words (``joint 'elbow'``).
        problem: what is wrong with it and what would be valid.
    """

    def __init__(self, source: str, element: str, problem: str) -> None:
        self.source = source
        self.element = element
        self.problem = problem
        super().__init__(f"{source}: {element} {problem}")


class FrameNotFound(LimbtrackError):
    """An IMU names a frame (link or fixed-joint child) the URDF does not have."""

    def __init__(self, name: str, available: Sequence[str]) -> None:
        self.name = name
        self.available = list(available)
        super().__init__(f"no frame {name!r} in the URDF; frames: {_listing(self.available)}")


class JointNotFound(LimbtrackError):
    """A joint to track (or to lock) is not a movable joint of the URDF."""

    def __init__(self, name: str, available: Sequence[str]) -> None:
        self.name = name
        self.available = list(available)
        super().__init__(
            f"no movable joint {name!r} in the URDF; movable joints: {_listing(self.available)}"
        )


class UnsupportedJoint(LimbtrackError):
    """A joint type limbtrack cannot track."""

    def __init__(self, name: str, kind: str, why: str = "") -> None:
        self.name = name
        self.kind = kind
        super().__init__(
            f"joint {name!r} is of type {kind}; "
            + (
                why
                or "limbtrack tracks revolute, continuous, prismatic and ball joints and a "
                "fixed, ball or floating root: lock it or split it into those"
            )
        )


class RecordingError(LimbtrackError):
    """A recording file is missing, malformed, or inconsistent with the limb."""


class MissingColumns(RecordingError):
    """The recording lacks columns an IMU needs."""

    def __init__(self, path: str, missing: Sequence[str], available: Sequence[str]) -> None:
        self.path = path
        self.missing = list(missing)
        self.available = list(available)
        super().__init__(
            f"{path}: missing column(s) {', '.join(self.missing)}; "
            f"columns present: {_listing(self.available)}"
        )


class NoTimeColumn(MissingColumns):
    """A recording without a ``time`` column, read without a sampling rate."""

    def __init__(self, path: str, available: Sequence[str]) -> None:
        self.path = path
        self.missing = ["time"]
        self.available = list(available)
        RecordingError.__init__(
            self,
            f"{path}: no 'time' column: give --rate HZ (API: rate_hz=HZ), the sampling rate, "
            f"or name the time stamps [s] 'time'; columns present: {_listing(self.available)}",
        )


class TimeStampError(RecordingError):
    """Time stamps that go backwards or repeat.

    Attributes:
        row: the data row (1-based, counting rows of readings).
        line: the line of the file (1-based, as an editor shows it), if known.
    """

    def __init__(
        self, path: str, row: int, previous: float, current: float, line: int | None = None
    ) -> None:
        self.path = path
        self.row = row
        self.line = line
        where = f" (line {line} of the file)" if line is not None else ""
        super().__init__(
            f"{path}: time stamps must increase strictly; data row {row} has time "
            f"{current!r} s after {previous!r} s{where}"
        )


class OutputError(LimbtrackError):
    """An output file or folder cannot be created or written (full disk, a folder that is a
    file, no permission, the output being an input)."""


class FilterDivergence(LimbtrackError):
    """The estimator's covariance lost positive definiteness and could not be repaired."""

    def __init__(self, sample: int, reason: str) -> None:
        self.sample = sample
        self.reason = reason
        super().__init__(f"the filter failed at sample {sample}: {reason}")


_SIGINT_SEEN = threading.Event()


@contextlib.contextmanager
def noting_interrupts() -> Iterator[None]:
    """Remember a Ctrl-C while the block runs, then raise KeyboardInterrupt as usual.

    A C library can swallow the KeyboardInterrupt raised in a callback and raise its own
    error with no link to it (pandas' CSV tokenizer: "Calling read(nbytes) on source
    failed"); :func:`interrupted` then still knows the run was interrupted. Installed only
    from the main thread and only over Python's default handler."""
    install = (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    )
    if not install:
        yield
        return

    def note(signum: int, frame: object) -> None:
        _SIGINT_SEEN.set()
        raise KeyboardInterrupt

    _SIGINT_SEEN.clear()
    signal.signal(signal.SIGINT, note)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def interrupted(e: BaseException | None) -> bool:
    """True when an exception is Ctrl-C or was caused by (or raised while handling) it, or
    when a Ctrl-C came inside :func:`noting_interrupts`: a library (the CSV parser) may
    wrap the KeyboardInterrupt in an error of its own, or drop it."""
    if _SIGINT_SEEN.is_set():
        return True
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


@contextlib.contextmanager
def quiet_libraries() -> Iterator[None]:
    """Within the block, the warnings of the libraries limbtrack builds on are not shown:
    numpy's floating-point warnings (an overflow on a reading of 1e300, which limbtrack's
    checks flag in their own words) and the ``warnings`` module's (limbtrack itself never
    warns through it: its warnings are lines of its own). The command line and the batch
    workers run under it."""
    import numpy as np

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        yield
