"""Safe outputs: nothing a user has is destroyed by a vdock command.

Every command that writes checks its outputs before it does any work
(:func:`check_output`, :func:`check_run_dir`): an output that exists is refused
unless ``--force`` (or the command's own editing flag, ``--write``), an input is
never an output, and a place that cannot be written (a missing or read-only
folder, a path under a file) is refused in one line.  Files are then written
atomically (:func:`atomic_write_bytes`, :func:`atomic_path`): into a temporary
file beside the target, then ``os.replace``, through a symlink to its target and
keeping the target's mode, so a failure leaves the old file whole.  A run's folder
(:class:`RunFolder`) keeps the earlier run until the new one is done.  A write that fails (a
full disk) is one line naming the user's file, never a temporary one (:func:`cannot_write`,
:func:`shown`), and leaves no temporary or empty file.
"""

from __future__ import annotations

import argparse
import errno
import os
import secrets
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Iterator, Optional

from vdock.errors import InputError, VdockError, keep_note

PathLike = str | os.PathLike

# what a write that failed says in its errno: the disk is full, over quota, the file too large, ...
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO})

_SHOWN: dict[str, str] = {}  # a temporary or .partial file being written -> how an error names it
_STAGED: dict[str, tuple[str, Path]] = {}  # a RunFolder's staging folder -> (its flag, the run folder)


def write_failure(exc: Optional[BaseException]) -> Optional[OSError]:
    """The OSError of a write that failed (:data:`WRITE_ERRNOS`) in ``exc`` or in what it was raised
    while handling: a writer that fails again as it cleans up (matplotlib's PDF and PNG writers on a
    full disk end in an AttributeError) hides the real cause in its chain."""
    seen: set = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS:
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _user_path(path: PathLike) -> tuple[Optional[str], str]:
    """(the flag, the path the user will see) of a file vdock writes: one in a RunFolder's staging
    folder is named by its place in the run folder."""
    p = os.fspath(path)
    staged = _STAGED.get(os.path.dirname(p))
    if staged is not None:
        return staged[0], os.fspath(staged[1] / os.path.basename(p))
    return None, p


def shown(path: PathLike) -> str:
    """How a one-line error names a file vdock writes: a temporary file by the user's flag and
    path (``--out r.mp4``, not ``.r.mp4.1a2b3c4d.tmp.mp4``), a ``.partial`` file by its flag."""
    p = os.fspath(path)
    if p in _SHOWN:
        return _SHOWN[p]
    flag, user = _user_path(p)
    return f"{flag} {user}" if flag else user


def why_unwritable(folder: PathLike) -> Optional[str]:
    """Why a block cannot be written in ``folder`` now (``No space left on device``...), or None:
    for a writer that does not say why it failed (OpenCV's video writer)."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".vdock-probe-")
    except OSError as exc:
        return exc.strerror or str(exc)
    try:
        os.write(fd, b"\0" * 4096)
        os.fsync(fd)
    except OSError as exc:
        return exc.strerror or str(exc)
    finally:
        os.close(fd)
        os.unlink(probe)
    return None


def cannot_write(path: PathLike, exc: OSError) -> InputError:
    """The one line for a write to ``path`` that failed (a full disk...), naming the user's file."""
    return InputError(f"{shown(path)}: cannot write ({exc.strerror or exc})")


def add_force(p: argparse.ArgumentParser) -> None:
    """The ``--force`` flag: replace outputs that exist."""
    p.add_argument("--force", action="store_true", help="replace outputs that exist (never an input)")


def real(path: PathLike) -> Path:
    """``path`` with symlinks resolved (a link is written through to its target)."""
    return Path(os.path.realpath(os.fspath(path)))


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether two paths name one file (hard links and symlinks included)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return real(a) == real(b)


def _nearest_existing(p: Path) -> Path:
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_writable_dir(folder: PathLike, flag: str, shown: PathLike) -> None:
    """Refuse unless a file can be created in ``folder`` or in the folders that would hold it.

    The test creates (and removes) a file: permission bits alone do not say it for root,
    for a read-only mount or an immutable folder."""
    base = _nearest_existing(Path(folder))
    if not base.is_dir():
        raise InputError(f"{flag} {shown}: {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".vdock-probe-")
    except OSError as exc:
        raise InputError(f"{flag} {shown}: cannot write in {base} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def check_given(path: PathLike, flag: str) -> Path:
    """``path`` as a Path, refused when empty: ``Path("")`` would be the current folder (the
    flags take :data:`vdock.argtypes.path`, which refuses it first)."""
    if not os.fspath(path).strip():
        raise InputError(f"{flag}: empty path")
    return Path(path)


def check_output(path: PathLike, flag: str, force: bool, inputs: Iterable[PathLike] = (),
                 may_exist: bool = False) -> Path:
    """Refuse ``path`` as an output file (one line naming ``flag``) when it is empty, an input, a
    folder, under a file or in a place that cannot be written, or when it exists and neither
    ``force`` nor ``may_exist`` (an editing flag) allows replacing it.  Returns the path."""
    p = check_given(path, flag)
    for i in inputs:
        if i is not None and same_file(p, i):
            raise InputError(f"{flag} {p}: is an input of this command; write elsewhere")
    target = real(p)
    if target.is_dir():
        raise InputError(f"{flag} {p}: is a folder, give a file name")
    if target.exists() and not (force or may_exist):
        raise InputError(f"{flag} {p}: exists; add --force to replace it")
    check_writable_dir(target.parent, flag, p)
    return p


def check_outputs_differ(outputs: dict[str, Optional[PathLike]]) -> None:
    """Refuse two flags naming one output file."""
    given = [(f, p) for f, p in outputs.items() if p is not None]
    for i, (fa, pa) in enumerate(given):
        for fb, pb in given[i + 1:]:
            if same_file(pa, pb):
                raise InputError(f"{fa} and {fb} name the same file {pa}")


def _tmp_beside(target: Path) -> Path:
    # the real suffix last: OpenCV and matplotlib choose the format by it
    return target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp{target.suffix}")


def _commit(tmp: Path, target: Path) -> None:
    try:
        st = target.stat()
    except FileNotFoundError:
        st = None
    if st is not None:  # keep the replaced file's mode (and owner, where allowed)
        os.chmod(tmp, st.st_mode & 0o7777)
        try:
            os.chown(tmp, st.st_uid, st.st_gid)
        except OSError:
            pass
    os.replace(tmp, target)


@contextmanager
def atomic_path(path: PathLike, flag: str = "output") -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix) for a writer that takes a file name; on a
    clean exit it replaces ``path`` (through a symlink, keeping the mode), on an error it is removed."""
    target = real(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{flag} {path}: cannot create {target.parent} ({exc.strerror})") from None
    tmp = _tmp_beside(target)
    staged_flag, user = _user_path(path)
    if flag == "output" and staged_flag:
        flag = staged_flag
    _SHOWN[os.fspath(tmp)] = user if flag == "output" else f"{flag} {user}"  # (no flag: the path alone)
    try:
        try:
            yield tmp
        except VdockError:
            raise
        except Exception as exc:  # the writer's own error for a full disk: said naming the user's file
            err = write_failure(exc)
            if err is None or err.filename not in (None, os.fspath(tmp)):
                raise
            raise cannot_write(tmp, err) from None
        if not tmp.exists():
            raise InputError(f"{flag} {path}: nothing was written")
        try:
            _commit(tmp, target)
        except OSError as exc:  # an immutable target, a place that turned read-only meanwhile
            raise InputError(f"{flag} {path}: cannot replace it ({exc.strerror}); it is unchanged") from None
    finally:
        _SHOWN.pop(os.fspath(tmp), None)
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: PathLike, data: bytes, flag: str = "output") -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path, flag) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise cannot_write(tmp, exc) from None


def atomic_write_text(path: PathLike, text: str, flag: str = "output") -> None:
    atomic_write_bytes(path, text.encode("utf-8"), flag)


def check_run_dir(path: PathLike, flag: str, force: bool, own_files: Iterable[str],
                  inputs: Iterable[PathLike] = ()) -> Path:
    """Refuse ``path`` as a run's output folder when it is a file, cannot be written, or already
    holds files (an earlier run) and ``force`` is not given; with ``force``, when one of the files
    it would replace (``own_files``, vdock's own, or their ``.partial`` files) is an input.
    Nothing is changed here (see :class:`RunFolder`)."""
    p = check_given(path, flag)
    if p.exists() and not p.is_dir():
        raise InputError(f"{flag} {p}: exists and is not a folder")
    if p.is_symlink() and not p.exists():
        raise InputError(f"{flag} {p}: is a symlink to {os.readlink(p)}, which does not exist")
    check_writable_dir(p, flag, p)
    if p.is_dir():
        held = sorted(q.name for q in p.iterdir())
        if held and not force:
            shown = ", ".join(held[:4]) + (", ..." if len(held) > 4 else "")
            raise InputError(f"{flag} {p}: holds an earlier run or other files ({shown}); "
                             f"add --force to replace vdock's files in it, or choose another folder")
        for name in (n for own in own_files for n in (own, partial_name(own))):
            for i in inputs:
                if i is not None and (p / name).exists() and same_file(p / name, i):
                    raise InputError(f"{flag} {p}: {name} in it is an input of this command; write elsewhere")
    return p


PARTIAL = ".partial"  # a file streamed while a run goes on: <name>.partial until the run is done


def partial_name(name: str) -> str:
    """The name a streamed output has until its run is done (``log.csv`` -> ``log.csv.partial``)."""
    return name + PARTIAL


STAGING_PREFIX = ".vdock-new-"  # the folder, inside a run's --out, holding its outputs until they are done


class RunFolder:
    """A run's output folder (checked first by :func:`check_run_dir`) in which an earlier run stays
    whole until this one is done (``with RunFolder(...) as out:``).

    Nothing of the earlier run is touched while the run goes on.  A file streamed meanwhile (a
    log, the finished runs of an evaluation) is written to ``<name>.partial`` (:meth:`partial`):
    a run that is interrupted or dies keeps everything it logged there, beside the earlier run's
    files.  The other outputs are written into a staging folder inside (:attr:`new`, removed when
    the ``with`` ends).  :meth:`commit` then moves each into place, replacing the earlier file
    atomically (through a symlink, keeping its mode, as :func:`atomic_path`), and removes vdock's
    own files of the earlier run that this one did not write, so two runs never mix.  All the
    writing is done before the first file is replaced.  Other files in the folder are never touched."""

    def __init__(self, path: PathLike, flag: str, own_files: Iterable[str]):
        self.path, self.flag, self.own = Path(path), flag, tuple(own_files)
        self._new: Optional[Path] = None
        self._partials: list[Path] = []
        #: whether the folder holds an earlier run (vdock's own files) that this one will replace
        self.earlier = any((self.path / n).is_file() or (self.path / n).is_symlink() for n in self.own)
        self._made = not self.path.exists()  # (then removed again if the run leaves nothing in it)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            for old in self.path.glob(STAGING_PREFIX + "*"):  # left by a run that was killed
                shutil.rmtree(old, ignore_errors=True)
        except OSError as exc:
            raise InputError(f"{flag} {self.path}: {exc.strerror}") from None

    def __enter__(self) -> "RunFolder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._new is not None:
            _STAGED.pop(os.fspath(self._new), None)
            shutil.rmtree(self._new, ignore_errors=True)
            self._new = None
        for p in self._partials:
            _SHOWN.pop(os.fspath(p), None)
            if exc_type is not None:  # the run failed or was interrupted: what it streamed is kept
                self._keep(p)
        self._partials.clear()
        if exc_type is not None and self._made:
            try:
                self.path.rmdir()  # (only when empty)
            except OSError:
                pass

    @staticmethod
    def _keep(p: Path) -> None:
        """A ``.partial`` file of a run that did not finish: removed when nothing was logged in it
        (empty, or only a CSV header), else kept and named in the line that ends the command."""
        try:
            if not p.is_file():
                return
            with open(p, "rb") as fh:
                head = fh.read(1 << 16)
            if head.count(b"\n") <= 1 and len(head) < (1 << 16):
                p.unlink()
                return
        except OSError:
            return
        keep_note(p, f"what it logged is kept in {p}")

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def __str__(self) -> str:
        return str(self.path)

    @property
    def new(self) -> Path:
        """The staging folder: write the run's outputs (other than streamed ones) here."""
        if self._new is None:
            try:
                self._new = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=self.path))
            except OSError as exc:
                raise InputError(f"{self.flag} {self.path}: cannot write in it ({exc.strerror})") from None
            _STAGED[os.fspath(self._new)] = (self.flag, self.path)
        return self._new

    def partial(self, name: str) -> Path:
        """The file to stream ``name`` into while the run goes on (one left by an earlier,
        interrupted run is replaced; a symlink there is removed, never written through)."""
        p = self.path / partial_name(name)
        try:
            if p.is_symlink() or p.exists():
                p.unlink()
        except OSError as exc:
            raise InputError(f"{self.flag} {self.path}: cannot remove {p.name} ({exc.strerror})") from None
        self._partials.append(p)
        _SHOWN[os.fspath(p)] = f"{self.flag} {p}"
        return p

    def commit(self, names: Iterable[str]) -> list[Path]:
        """Move the run's outputs ``names`` (each from the staging folder, or else its ``.partial``
        file) into place, in that order, then remove vdock's own files (and ``.partial`` files) of
        the earlier run that are not among them.  Returns the outputs' paths."""
        names = list(names)
        for name in names:
            staged = self.new / name
            self._move(staged if staged.exists() else self.path / partial_name(name), self.path / name)
        for name in self.own:
            for q in (self.path / name, self.path / partial_name(name)):
                if q.name in names:
                    continue
                try:
                    if q.is_file() or q.is_symlink():
                        q.unlink()
                except OSError as exc:
                    raise InputError(f"{self.flag} {self.path}: cannot remove the earlier run's {q.name} "
                                     f"({exc.strerror})") from None
        return [self.path / name for name in names]

    def _move(self, src: Path, target: Path) -> None:
        with atomic_path(target, self.flag) as tmp:
            try:
                os.replace(src, tmp)
            except OSError as exc:
                if exc.errno != errno.EXDEV:
                    raise InputError(f"{self.flag} {target}: cannot write its new version "
                                     f"({exc.strerror or exc})") from None
                shutil.copyfile(src, tmp)  # a symlink to another file system: copied there
        src.unlink(missing_ok=True)
