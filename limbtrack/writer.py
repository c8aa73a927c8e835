"""The one way limbtrack writes a file: only regular files or new names, never an input.

Every file limbtrack writes — estimates, OpenSim motions and models, orientation tables,
fit summaries, figures, replays, converted recordings, the demo's files — is opened here, by
one of three primitives:

* :func:`open_text`: a file written as it is produced (the estimates CSV, streamed so that
  an interrupted run leaves the rows written so far);
* :func:`atomic_text` / :func:`atomic_bytes`: a file that appears complete or not at all
  (a temporary file in the same folder, moved into place with :func:`os.replace`);
* :func:`write_text` / :func:`write_bytes`: a whole file at once, atomically.

Each refuses, with one line naming the path (:class:`~limbtrack.errors.OutputError`):

* a path that exists and is not a regular file: a device (``/dev/full``), a FIFO, a
  socket, a folder. A symbolic link is judged by what it points to. Renaming a temporary
  file over a device node would replace the node; writing into a FIFO would hang or feed
  another program;
* a path that is one of the files the run reads (:func:`reading`): compared by identity
  (device and inode), so that a hard link or a symbolic link to an input is that input.

:func:`check_outputs` checks a whole run before any computing starts: every output is a
regular file or a new name, none is an input, and no two outputs are one file (the fit
summary beside the estimates included). The primitives check again when they open, so that
what was checked is what is written.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TextIO, Union

from limbtrack.errors import OutputError

StrPath = Union[str, os.PathLike]  # noqa: UP007 (an alias: evaluated at import)
#: A path, or (path, what it is: "the recording", "--orientations", ...) for messages.
Labelled = Union[StrPath, tuple[StrPath, str]]  # noqa: UP007

#: The files the current run reads, by identity -> (path, role); see :func:`reading`.
_READING: contextvars.ContextVar[dict[object, tuple[Path, str]] | None] = contextvars.ContextVar(
    "limbtrack_reading", default=None
)


def _reading() -> dict[object, tuple[Path, str]]:
    return dict(_READING.get() or {})


def _kind_of(mode: int) -> str | None:
    """What a file that is not a regular file is, in words (None for a regular file)."""
    if stat.S_ISREG(mode):
        return None
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def identity(path: StrPath) -> tuple[int, int] | str:
    """What makes two paths one file: (device, inode) if it exists (a hard link or a
    symbolic link to it is the same file), else its resolved absolute path."""
    try:
        st = os.stat(path)
    except OSError:
        return os.path.realpath(path)
    return (st.st_dev, st.st_ino)


def _split(item: Labelled, default: str) -> tuple[Path, str]:
    if isinstance(item, tuple):
        return Path(item[0]), item[1]
    return Path(item), default


def _normalise(
    items: Iterable[Labelled] | Mapping[StrPath, str], default: str
) -> list[tuple[Path, str]]:
    if isinstance(items, Mapping):
        return [(Path(p), role) for p, role in items.items()]
    return [_split(item, default) for item in items]


def refuse_special(path: StrPath, what: str = "output") -> None:
    """Raise unless ``path`` is a regular file or does not exist yet.

    Raises:
        OutputError: ``path`` is a device, a FIFO, a socket or a folder (one line naming it).
    """
    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):  # a new name (its folder comes later)
        return
    except OSError as e:
        raise OutputError(f"cannot write {what} to {path}: {e.strerror or e}") from None
    kind = _kind_of(mode)
    if kind == "a folder":
        raise OutputError(f"{what} {path} is a folder; give a file name")
    if kind is not None:
        raise OutputError(
            f"{what} {path} is {kind}, not a regular file; limbtrack writes only regular "
            "files: give a file name"
        )


def _refuse_input(path: Path, inputs: Mapping[object, tuple[Path, str]], what: str) -> None:
    key = identity(path)
    if key in inputs:
        same, role = inputs[key]
        which = "itself" if os.path.abspath(path) == os.path.abspath(same) else f"{same}"
        raise OutputError(
            f"{what} {path} is the {role} {which}; choose another file (the {role} is never "
            "overwritten)"
        )


def check_outputs(
    outputs: Iterable[Labelled] | Mapping[StrPath, str],
    inputs: Iterable[Labelled] | Mapping[StrPath, str] = (),
) -> None:
    """Raise if a run's outputs could destroy a file: an output that is not a regular file
    or a new name, an output that is one of the inputs, or two outputs that are one file.

    Args:
        outputs: the paths the run writes, each a path or (path, label); a mapping
            path -> label also works. The label names it in messages (default "output").
        inputs: the paths the run reads, each a path or (path, role) (default role
            "recording"), or a mapping path -> role.

    Files are compared by identity (device and inode): a hard link or a symbolic link to an
    input is that input; paths that do not exist yet by their resolved absolute path.

    Raises:
        OutputError: one line naming the path(s).
    """
    by_identity: dict[object, tuple[Path, str]] = {
        identity(p): (p, role) for p, role in _normalise(inputs, "recording")
    }
    by_identity.update(_reading())
    seen: dict[object, tuple[Path, str]] = {}
    for out, label in _normalise(outputs, "output"):
        refuse_special(out, label)
        _refuse_input(out, by_identity, label)
        key = identity(out)
        if key in seen:
            first, first_label = seen[key]

            def named(path: Path, label: str) -> str:
                return f"{path}" if label == "output" else f"{path} ({label})"

            raise OutputError(
                f"outputs {named(first, first_label)} and {named(out, label)} are the same "
                "file" + ("" if first_label == label == "output" else "; give each its own name")
            )
        seen[key] = (out, label)


@contextlib.contextmanager
def reading(inputs: Iterable[Labelled] | Mapping[StrPath, str]) -> Iterator[None]:
    """Within the block, every writer refuses the files in ``inputs`` (by identity), on top
    of the inputs each call names. The command line wraps each command in it."""
    current = _reading()
    for path, role in _normalise(inputs, "recording"):
        key = identity(path)
        if isinstance(key, tuple):  # only files that exist can be read
            current[key] = (path, role)
    token = _READING.set(current)
    try:
        yield
    finally:
        _READING.reset(token)


def _guard(path: Path, inputs: Iterable[Labelled], what: str) -> None:
    """The checks every primitive makes when it opens ``path``."""
    refuse_special(path, what)
    by_identity = _reading()
    by_identity.update({identity(p): (p, role) for p, role in _normalise(inputs, "recording")})
    _refuse_input(path, by_identity, what)


def make_parent(path: Path) -> None:
    """Create the folders above ``path`` if they do not exist.

    Raises:
        OutputError: a file is in the way, or the folder cannot be created.
    """
    parent = path.parent
    ancestor = parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise OutputError(f"cannot create the folder {parent} for {path}: {ancestor} is a file")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(
            f"cannot create the folder {parent} for {path}: {e.strerror or e}"
        ) from None


def open_text(path: StrPath, inputs: Sequence[Labelled] = (), what: str = "output") -> TextIO:
    """``path`` opened for writing text (UTF-8, ``newline=""``), emptied, for a file written
    as it is produced.

    The path is checked before it is opened (:func:`refuse_special`, the run's inputs), and
    the open file again (``fstat``) before it is emptied: a FIFO is opened without waiting
    for a reader, and nothing is truncated unless it is a regular file that no input is.

    Raises:
        OutputError: naming the path.
    """
    path = Path(path)
    _guard(path, inputs, what)
    flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as e:
        raise OutputError(f"cannot write {what} to {path}: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        kind = _kind_of(st.st_mode)
        if kind is not None:
            raise OutputError(f"{what} {path} is {kind}, not a regular file; give a file name")
        os.set_blocking(fd, True)
        os.ftruncate(fd, 0)
        return os.fdopen(fd, "w", newline="", encoding="utf-8")
    except OutputError:
        os.close(fd)
        raise
    except OSError as e:
        os.close(fd)
        raise OutputError(f"cannot write {what} to {path}: {e.strerror or e}") from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def _atomic(path: StrPath, binary: bool, inputs: Sequence[Labelled], what: str) -> Iterator:
    path = Path(path)
    _guard(path, inputs, what)
    make_parent(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would outlive the replace
        if binary:
            with os.fdopen(fd, "wb") as f:
                yield f
        else:
            with os.fdopen(fd, "w", newline="", encoding="utf-8") as f:
                yield f
        _guard(path, inputs, what)  # what is replaced is still a regular file or nothing
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_text(path: StrPath, inputs: Sequence[Labelled] = (), what: str = "output"):
    """A text file (UTF-8) in ``path``'s folder that replaces ``path`` only when the block
    succeeds, with the permissions a file opened for writing gets (not mkstemp's 0600).

    Raises:
        OutputError: ``path`` is not a regular file or a new name, or is an input.
    """
    return _atomic(path, False, inputs, what)


def atomic_bytes(path: StrPath, inputs: Sequence[Labelled] = (), what: str = "output"):
    """As :func:`atomic_text`, for bytes (figures)."""
    return _atomic(path, True, inputs, what)


def write_text(
    path: StrPath, text: str, inputs: Sequence[Labelled] = (), what: str = "output"
) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_text`)."""
    with atomic_text(path, inputs, what) as f:
        f.write(text)
    return Path(path)


def write_bytes(
    path: StrPath, data: bytes, inputs: Sequence[Labelled] = (), what: str = "output"
) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_bytes`)."""
    with atomic_bytes(path, inputs, what) as f:
        f.write(data)
    return Path(path)


def save_figure(fig: object, path: StrPath, inputs: Sequence[Labelled] = (), **savefig) -> Path:
    """A matplotlib figure as a PNG at ``path``, atomically (``fig.savefig`` into the
    temporary file; the format from ``path``'s suffix, PNG by default)."""
    path = Path(path)
    savefig.setdefault("format", path.suffix.lstrip(".").lower() or "png")
    with atomic_bytes(path, inputs, "figure") as f:
        fig.savefig(f, **savefig)  # type: ignore[attr-defined]
    return path


def temporary_file(folder: StrPath, prefix: str, suffix: str) -> Path:
    """A new, empty file in ``folder`` (created exclusively: never an existing file), for
    intermediate results; the caller removes it."""
    fd, name = tempfile.mkstemp(dir=folder, prefix=prefix, suffix=suffix)
    os.close(fd)
    return Path(name)


__all__ = [
    "atomic_bytes",
    "atomic_text",
    "check_outputs",
    "identity",
    "make_parent",
    "open_text",
    "reading",
    "refuse_special",
    "save_figure",
    "temporary_file",
    "write_bytes",
    "write_text",
]
