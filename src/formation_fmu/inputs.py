"""Files from outside, opened only when they are regular files, and read with a bound.

A path a user gives (or a file names) may be anything: ``/dev/zero`` never
ends, a FIFO blocks its reader until someone writes, a link may point at
either.  :func:`open_regular` opens without blocking (``O_NONBLOCK``: a FIFO
opens at once) and refuses what ``fstat`` does not call a regular file, so no
read of the package waits on a device or a pipe; :func:`read_regular` also
stops at a byte bound, so no file exhausts memory.  The file is checked after
it is opened (``fstat`` on the open descriptor), so a link swapped in between
is seen too.

Both raise :class:`InputFileError` (an :class:`~formation_fmu.errors.InputError`,
exit 2): the reason; each caller turns it into its own error (a scenario file's,
an SSP file's) with the file named as the user knows it.
"""
import errno
import os
import stat

from .errors import InputError

#: What a file that is not a regular one is, by its ``st_mode``.
_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISDIR, "a folder"))


class InputFileError(InputError, ValueError):
    """A file that cannot be read as input: ``reason`` (the caller names the file)."""

    def __init__(self, reason):
        super().__init__(reason)
        self.reason = reason


def kind(mode):
    """What a file of ``st_mode`` *mode* is, in words (``"a FIFO (named pipe)"``)."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path):
    """The regular file *path* opened for reading in binary (a file object), never blocking.

    Raises
    ------
    InputFileError
        No such file, a device, FIFO, socket or folder (named), a name too long,
        any other OSError as its reason.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputFileError("no such file") from None
    except IsADirectoryError:
        raise InputFileError("is a folder, not a file") from None
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            raise InputFileError("the path is too long for this system (ENAMETOOLONG)") \
                from None
        raise InputFileError(f"cannot read: {exc.strerror or exc}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise InputFileError(f"is {kind(mode)}, not a regular file; refusing to read it")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path, limit):
    """The bytes of the regular file *path*, at most *limit* of them.

    Raises
    ------
    InputFileError
        As :func:`open_regular`; or the file is larger than *limit* bytes
        (counted as read, not as ``st_size`` says), or a read fails.
    """
    with open_regular(path) as f:
        try:
            data = f.read(limit + 1)
        except OSError as exc:
            raise InputFileError(f"cannot read: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise InputFileError(f"larger than {limit} bytes (the limit for this file); "
                             "refusing to read it")
    return data


def shown(path, limit=200):
    """*path* as a message shows it: whole up to *limit* characters, else its start and end
    around ``...`` (a 4,100-character path does not fill the terminal)."""
    text = str(path)
    if len(text) <= limit:
        return text
    return f"{text[:limit // 2]}...({len(text)} characters)...{text[-limit // 4:]}"


def exists(path):
    """``Path(path).exists()`` that is False, not an OSError, for a name too long (ENAMETOOLONG)
    or any other path the system cannot look up."""
    try:
        os.stat(path)
    except (OSError, ValueError):
        return False
    return True
