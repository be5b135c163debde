"""Atomic file output: write under a temporary name, rename when complete.

Temporary outputs are named `.<name>.<pid>.<random>.partial` next to the target, so a later
run can tell a partial of a killed run (its pid is gone: removed, and said so on stderr) from
one that another live process is still writing (left alone).
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_write", "file_sha256", "partial_dir", "remove_stale_partials", "replace_path"]

_RENAME_EXCHANGE = 2  # linux/fs.h


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_partials(final: str | os.PathLike[str]) -> list[Path]:
    """Remove `.<name>.<pid>.*.partial` next to `final` whose pid no longer runs; returns them."""
    final = Path(final)
    removed: list[Path] = []
    if not final.parent.is_dir():
        return removed
    for p in final.parent.glob(f".{final.name}.*.partial"):
        pid = p.name[len(final.name) + 2 :].split(".", 1)[0]
        if not pid.isdigit() or _pid_alive(int(pid)):
            continue
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        removed.append(p)
        print(f"removed {p}: a partial output left by a killed run", file=sys.stderr)
    return removed


def _temp_name(final: Path, make_dir: bool) -> Path:
    prefix = f".{final.name}.{os.getpid()}."
    if make_dir:
        return Path(tempfile.mkdtemp(prefix=prefix, suffix=".partial", dir=final.parent))
    fd, name = tempfile.mkstemp(prefix=prefix, suffix=".partial", dir=final.parent)
    os.close(fd)
    return Path(name)


@contextmanager
def partial_dir(final: str | os.PathLike[str]) -> Iterator[Path]:
    """A new empty temporary folder next to `final` (stale partials of killed runs removed first),
    removed on exit whatever happens (move what you keep out of it with `replace_path`)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(final)
    tmp = _temp_name(final, make_dir=True)
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def replace_path(src: Path, final: Path) -> None:
    """Move `src` to `final`, replacing what is there; at every instant the old or the new exists.

    Files: `os.replace`. Folders over an existing folder: an atomic swap (Linux renameat2
    RENAME_EXCHANGE), then the old one is deleted; elsewhere the old is renamed aside first and
    put back if the second rename fails.
    """
    if not (final.is_dir() and not final.is_symlink()):
        os.replace(src, final)
        return
    if not src.is_dir():
        raise IsADirectoryError(errno.EISDIR, "a folder is in the way of the output file", str(final))
    if _exchange(src, final):
        shutil.rmtree(src)
        return
    aside = final.parent / f".{final.name}.{os.getpid()}.old.partial"
    os.replace(final, aside)
    try:
        os.replace(src, final)
    except BaseException:
        os.replace(aside, final)
        raise
    shutil.rmtree(aside)


def _exchange(a: Path, b: Path) -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, f"cannot swap {a} and {b}: {os.strerror(err)}")


@contextmanager
def atomic_write(path: str | os.PathLike[str], *, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary path next to `path`; on success move it to `path` (`replace_path`).

    On an exception (KeyboardInterrupt and signals turned into one included) the temporary file
    or folder is removed and `path` is untouched. `overwrite=False` refuses an existing `path`
    (FileExistsError).
    """
    final = Path(path)
    if not overwrite and final.exists():
        raise FileExistsError(f"{final} exists; refusing to overwrite it")
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(final)
    tmp = _temp_name(final, make_dir=False)
    tmp.unlink()  # callers create the file (or folder) themselves
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"nothing was written to {tmp} for {final}")
        replace_path(tmp, final)
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp.exists():
            tmp.unlink()
        raise


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes, read in 4 MiB blocks (what `sha256sum` prints)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 22):
            h.update(block)
    return h.hexdigest()
