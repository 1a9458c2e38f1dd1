"""Atomic outputs: every file the tool writes goes through a temporary file and a rename.

A reader never sees a partial output: either the previous complete file (or none) or the
new complete one. Temporary files live beside the target (same filesystem, so
:func:`os.replace` is atomic) and are removed when the write fails or is interrupted; the
temporaries still open are listed (:func:`remove_open_temporaries`) so that
:func:`loganalytics.interrupt.hard_exit`, which ends the process without unwinding, can remove
them too. A process killed with SIGKILL cannot clean up: its temporaries are named
``.<target name>.loganalytics-<pid>-<random><suffix>.tmp`` (``.old`` for a directory being
replaced), and the next atomic write into the same directory removes those whose process is gone
(:func:`remove_stale_temporaries`).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

# The temporaries of the atomic writes in progress in this process. Process-wide on purpose: the
# interrupt backstop that ends the process without unwinding has no other way to find them.
_OPEN: set[Path] = set()


_TAG = "loganalytics"
_STALE = re.compile(rf"^\..+\.{_TAG}-(\d+)-[^/]*\.(tmp|old)$")


def _prefix(target: Path) -> str:
    return f".{target.name}.{_TAG}-{os.getpid()}-"


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_temporaries(directory: str | Path) -> list[Path]:
    """Remove the temporaries in ``directory`` left by atomic writes whose process no longer runs
    (killed with SIGKILL, or a crashed machine); returns what was removed. Live writers' are kept."""
    removed = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(directory):
            match = _STALE.match(entry.name)
            if match and int(match.group(1)) != os.getpid() and not _process_alive(int(match.group(1))):
                with contextlib.suppress(OSError):
                    shutil.rmtree(entry.path) if entry.is_dir(follow_symlinks=False) else os.unlink(entry.path)
                    removed.append(Path(entry.path))
    return removed


def remove_open_temporaries() -> None:
    """Best-effort removal of every temporary an atomic write in progress holds (files and directories)."""
    for path in list(_OPEN):
        with contextlib.suppress(OSError):
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        _OPEN.discard(path)


@contextlib.contextmanager
def atomic_path(target: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    The writer may create the file at the yielded path however it likes (polars, numpy,
    rerun...). ``suffix`` defaults to the target's, for writers that dispatch on it.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(target.parent)
    fd, tmp = tempfile.mkstemp(prefix=_prefix(target), suffix=(target.suffix if suffix is None else suffix) + ".tmp",
                               dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    _OPEN.add(tmp_path)
    try:
        yield tmp_path
        if tmp_path.is_file():
            os.chmod(tmp_path, _ordinary_file_mode())
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise
    finally:
        _OPEN.discard(tmp_path)


def _same_or_inside(a: Path, b: Path) -> bool:
    """Whether path ``a`` is ``b`` or lies inside directory ``b`` (after resolving links; hard links too)."""
    ra, rb = a.resolve(), b.resolve()
    if ra == rb or ra.is_relative_to(rb):
        return True
    with contextlib.suppress(OSError):
        return a.exists() and b.exists() and os.path.samefile(a, b)
    return False


def check_outputs(outputs: Iterable[str | Path | None], inputs: Iterable[str | Path | None] = (), *,
                  suffix: str | tuple[str, ...] | None = None) -> None:
    """Refuse, before any work, an output that is an input or holds one (an output directory is
    replaced whole), and two outputs that are the same path: :class:`InputError` naming both.

    ``suffix`` (one, or a tuple of choices): the outputs are files, so each must end in it and
    must not be an existing directory. ``None`` entries (options not given) are skipped. Every
    command that writes calls this once, with all its outputs and inputs.
    """
    from loganalytics.errors import InputError

    outs = [Path(p) for p in outputs if p is not None]
    ins = [Path(p) for p in inputs if p is not None]
    if suffix is not None:
        choices = (suffix,) if isinstance(suffix, str) else tuple(suffix)
        for out in outs:
            if out.suffix not in choices:
                raise InputError(out, f"the output must be a {' or '.join(choices)} file")
            if out.is_dir():
                raise InputError(out, f"is a directory; give a {' or '.join(choices)} file name")
    for i, out in enumerate(outs):
        for src in ins:
            if _same_or_inside(src, out):
                raise InputError(out, f"the output would overwrite the input {src}; choose another output path")
        for other in outs[i + 1:]:
            if _same_or_inside(other, out) or _same_or_inside(out, other):
                raise InputError(out, f"given twice as an output (also {other}); choose distinct output paths")


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _ordinary_file_mode() -> int:
    """The mode ``open()`` would give a new file (``mkstemp`` creates it 0600, ``mkdtemp`` 0700)."""
    return 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_dir(target: str | Path) -> Iterator[Path]:
    """Yield a fresh temporary directory beside ``target``; swap it in place of ``target`` on success."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(target.parent)
    tmp_path = Path(tempfile.mkdtemp(prefix=_prefix(target), suffix=".tmp", dir=target.parent))
    _OPEN.add(tmp_path)
    try:
        yield tmp_path
        os.chmod(tmp_path, _ordinary_file_mode() | (0o111 & ~_umask()))
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=_prefix(target), suffix=".old", dir=target.parent))
            os.replace(target, old / "previous")
            os.replace(tmp_path, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp_path, target)
    except BaseException:
        shutil.rmtree(tmp_path, ignore_errors=True)
        raise
    finally:
        _OPEN.discard(tmp_path)


def atomic_write_bytes(target: str | Path, data: bytes) -> Path:
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
    return Path(target)


def atomic_write_text(target: str | Path, text: str) -> Path:
    return atomic_write_bytes(target, text.encode("utf-8"))
