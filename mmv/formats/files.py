"""Reading and writing mmv's files: every JSON file is read through :func:`read_json`, every
output written through :func:`write_bytes_atomic`.

Reading turns every way a file can fail (missing, unreadable, not UTF-8, malformed, nested too
deep, a path with a NUL byte or a name too long, a symlink loop) into one :class:`InputError`
naming the file. Writing goes to a temporary file in the target's folder and a rename, so that
a crash or a full disk never leaves a half-written file; a target that is not a regular file
is refused, never replaced. :func:`check_output` refuses, before any work, a target the
command could not or must not write (docs/formats.md, "Outputs").
"""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

from mmv.errors import InputError, OutputError


def _os_reason(e: OSError) -> str:
    if e.errno == errno.ENAMETOOLONG:
        return "the path or a name in it is too long"
    if e.errno == errno.ELOOP:
        return "a symbolic link loop"
    return e.strerror or str(e)


def stat_path(path: Path | str, what: str) -> os.stat_result | None:
    """``os.stat`` of a path given by a user or a file, None when nothing is there.

    Raises
    ------
    InputError : a NUL byte in the path, a name too long, a symlink loop, no permission.
    """
    try:
        return os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except ValueError:  # os.stat's "embedded null byte"
        raise InputError(f"{str(path)!r}: {what}: the path holds a NUL byte") from None
    except OSError as e:
        raise InputError(f"{path}: {what}: {_os_reason(e)}") from None


def read_text_file(path: Path, what: str) -> str:
    """A UTF-8 text file's text, or one InputError naming the file and ``what`` it is (a pose
    file, an intrinsics file): unreadable, or not UTF-8."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read the {what}: "
                         f"{getattr(e, 'strerror', None) or e}") from None


def read_json(path: Path, what: str) -> dict:
    """Read a JSON object, turning every failure into one :class:`InputError` naming ``path``.

    Parameters
    ----------
    path : the file.
    what : what the file is, for the messages ("calibration file").
    """
    obj = read_json_value(path, what)
    if not isinstance(obj, dict):
        raise InputError(f"{path}: the top level must be a JSON object")
    return obj


def read_json_value(path: Path, what: str) -> object:
    """Read a JSON file of any top-level value (:func:`read_json` for an object): the one
    place mmv parses JSON."""
    path = Path(path)
    st = stat_path(path, what)
    if st is None:
        raise InputError(f"{path}: {what} not found")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path}: {what} is not a regular file")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"{path}: {what}: cannot read: {_os_reason(e)}") from None
    try:
        obj = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    except json.JSONDecodeError as e:
        raise InputError(
            f"{path}: malformed JSON at line {e.lineno} column {e.colno}: {e.msg}"
        ) from None
    except RecursionError:
        raise InputError(f"{path}: malformed JSON: nested too deeply") from None
    except ValueError as e:  # e.g. an integer of more digits than Python converts
        raise InputError(f"{path}: malformed JSON: {e}") from None
    return obj


def check_output(path: Path | str, flag: str, inputs: Iterable[Path | str] = ()) -> Path:
    """``path`` as a Path when a command may write it, checked before the command does any
    work; else an :class:`InputError` naming ``flag``.

    Refused: an empty name, a NUL byte, a name too long; a target that exists and is not a
    regular file (a folder, a symlink, a device, a FIFO: mmv never replaces one); one of the
    command's ``inputs`` (the same file under any name); a target under a regular file, or in
    a folder where no file can be made (read-only, /proc).
    """
    text = str(path)
    if not text:
        raise InputError(f"{flag}: the file name is empty")
    if "\0" in text:
        raise InputError(f"{flag} {text!r}: the path holds a NUL byte")
    path = Path(text)
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        st = None
    except OSError as e:
        raise InputError(f"{flag} {path}: {_os_reason(e)}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InputError(f"{flag} {path}: is a folder; give a file name")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise InputError(f"{flag} {path}: exists and is not a regular file (a link, device "
                         "or FIFO); mmv only replaces regular files")
    for source in inputs:
        try:
            src = os.stat(source)
        except (OSError, ValueError):  # an input that cannot be read is not the output
            src = None
        same = os.path.abspath(source) == os.path.abspath(path) or (
            st is not None and src is not None
            and (src.st_dev, src.st_ino) == (st.st_dev, st.st_ino))
        if same:
            raise InputError(f"{flag} {path} is {source}, an input of this command; "
                             "write the output to another file")
    if len(os.fsencode(path.name)) > 255:
        raise InputError(f"{flag} {path}: the file name is too long")
    _check_folder_writable(path.parent, flag, path)
    return path


def refuse_existing(out_dir: Path | str, names: Sequence[str], what: str, advice: str,
                    replace: bool = False) -> None:
    """Check, before any work, that a new dataset may be written into ``out_dir``: each of
    ``names`` can be written there (:func:`check_output`), and none exists yet (not even as a
    dangling link) unless ``replace``. An InputError otherwise: "OUT already holds WHAT
    (NAME); ADVICE"."""
    for name in names:
        path = Path(out_dir) / name
        if not replace and os.path.lexists(path):
            raise InputError(f"{out_dir} already holds {what} ({name}); {advice}")
        check_output(path, "OUT_DIR")


def _check_folder_writable(folder: Path, flag: str, path: Path) -> None:
    """Make (and remove) a file in the nearest existing folder of ``folder``, leaving nothing
    behind: a permission check would let root pass where /proc still refuses."""
    existing = folder
    while True:
        try:
            st = os.stat(existing)
            break
        except (FileNotFoundError, NotADirectoryError):
            if existing.parent == existing:
                raise InputError(f"{flag} {path}: no such folder") from None
            existing = existing.parent
        except OSError as e:
            raise InputError(f"{flag} {path}: {_os_reason(e)}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise InputError(f"{flag} {path}: {existing} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".mmv-probe.", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise InputError(f"{flag} {path}: cannot write in {existing}: {_os_reason(e)}") \
            from None


def _write_fully(fd: int, data: bytes) -> None:
    """Write every byte of ``data`` to ``fd`` and flush it to the disk (the seam the
    fault-injection tests replace with a full disk)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
    os.fsync(fd)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Raises
    ------
    InputError : ``path`` exists and is not a regular file (it is never replaced).
    OutputError : the folder cannot be made, the disk is full, the rename failed; nothing
        is left behind, and an existing file at ``path`` is unchanged.
    """
    write_files_atomic([(Path(path), data)])


def write_files_atomic(files: Sequence[tuple[Path, bytes]]) -> None:
    """Write several files so that a failure changes none of them: every temporary file is
    written (and flushed to the disk) before the first rename, so a full disk or a refused
    target leaves every target as it was; a rename refused after others went through puts
    those back (the file each replaced, or none). Errors as :func:`write_bytes_atomic`."""
    pending: list[tuple[str, Path]] = []  # (temporary file, target)
    # (target, a hard link to the file it replaced, or None when it replaced none): undone
    # if a later rename fails, so that a page is never left without its PDF, or beside an
    # older one.
    renamed: list[tuple[Path, str | None]] = []
    path = None
    try:
        for path, data in files:
            path = Path(path)
            _refuse_non_regular(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:200]}.", suffix=".tmp",
                                       dir=path.parent)
            pending.append((tmp, path))
            try:
                # mkstemp makes the file private (0600); give it the mode open() would have.
                umask = os.umask(0)
                os.umask(umask)
                os.fchmod(fd, 0o666 & ~umask)
                _write_fully(fd, data)
            finally:
                os.close(fd)
        while pending:
            tmp, path = pending[0]
            old = _keep_old(tmp, path) if len(files) > 1 else None
            try:
                os.replace(tmp, path)
            except BaseException:
                _discard(old)
                raise
            renamed.append((path, old))
            pending.pop(0)
        for _, old in renamed:
            _discard(old)
        renamed.clear()
    except InputError:
        raise
    except (OSError, ValueError) as e:
        raise OutputError(f"{path}: cannot write: {_reason(e)}") from None
    finally:
        for target, old in reversed(renamed):
            _put_back(target, old)
        for tmp, _ in pending:
            _discard(tmp)


# What _keep_old gives when the file system links no file: the rename is then not undone.
_NO_UNDO = ""


def _keep_old(tmp: str, path: Path) -> str | None:
    """A hard link to the file at ``path`` beside ``tmp`` (named after it, so unique), to put
    back if a later rename fails; None when no file is there (undone by removing the new
    one); :data:`_NO_UNDO` when the file system links no file."""
    old = tmp[: -len(".tmp")] + ".old.tmp"
    try:
        os.link(path, old, follow_symlinks=False)
    except FileNotFoundError:
        return None
    except OSError:
        return _NO_UNDO
    return old


def _put_back(target: Path, old: str | None) -> None:
    try:
        if old is None:
            os.unlink(target)
        elif old != _NO_UNDO:
            os.replace(old, target)
    except OSError:
        pass


def _discard(path: str | None) -> None:
    if path:
        try:
            os.unlink(path)
        except OSError:
            pass


def _refuse_non_regular(path: Path) -> None:
    """InputError when ``path`` exists and is not a regular file (it is never replaced)."""
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path}: exists and is not a regular file (a folder, link, device "
                         "or FIFO); mmv only replaces regular files")


def _reason(e: Exception) -> str:
    return _os_reason(e) if isinstance(e, OSError) else "the path holds a NUL byte"


def json_bytes(obj: object) -> bytes:
    """``obj`` as mmv writes JSON: indented, UTF-8, a trailing newline, no NaN."""
    return (json.dumps(obj, indent=2, allow_nan=False) + "\n").encode("utf-8")


def write_json_atomic(path: Path, obj: object) -> None:
    """Write ``obj`` as indented JSON (trailing newline), atomically."""
    write_bytes_atomic(path, json_bytes(obj))


# Millimetres per unit of a length in another tool's file (mmv import, mmv export).
LENGTH_UNITS_MM = {"m": 1000.0, "mm": 1.0}
