"""The robot link's authentication: a pre-shared key, a session key per nonce exchange, an
HMAC-SHA256 tag on every datagram (docs/hil.md, "Authentication").

* :func:`keygen` writes 32 random bytes (:func:`secrets.token_bytes`) to a new file of
  mode 0600; :func:`load_key` reads one back and refuses a file that group or others may
  read, that is not a regular file or not exactly 32 bytes (:class:`KeyFileError`, exit 2).
* A HELLO is tagged under the pre-shared key K itself.  Its answer, and every datagram of
  the session after it, under the session key
  ``K_s = HMAC-SHA256(K, b"FMNL session key" + <HIQIQ>(robot_id, C, N_c, R, N_r))``
  (:func:`session_key`): C, N_c the controller's session and nonce (in its HELLO), R, N_r
  the robot's session and its nonce, fresh for each HELLO of a new controller session it
  answers.  An old session's datagrams were tagged under another K_s: a replay into a new
  session does not verify.
* The tag (:func:`.protocol.sign`) is the first :data:`.protocol.TAG_SIZE` (16) bytes of
  HMAC-SHA256 over every byte of the datagram before it (the CRC included); it is compared
  in constant time (:func:`hmac.compare_digest`).

Nothing is encrypted: anyone on the path reads the states and torques.

Examples
--------
>>> k = bytes(32)
>>> len(session_key(k, 1, 7, 8, 9, 10)), session_key(k, 1, 7, 8, 9, 10) != session_key(k, 1, 7, 8, 9, 11)
(32, True)
"""
import hmac
import os
import secrets
import stat
import struct

from ...errors import InputError
from . import protocol as P
from .protocol import TAG_SIZE, sign

#: Bytes of a pre-shared key.
KEY_SIZE = 32
#: Nonce exchanges a robot keeps at most (answered HELLOs of sessions not yet followed; the
#: oldest goes first, never the one followed).
EXCHANGES_MAX = 8
_LABEL = b"FMNL session key"
_IDS = struct.Struct("<HIQIQ")


class KeyFileError(InputError):
    """A key file that cannot be used: missing, readable by group or others, not a regular
    file, not :data:`KEY_SIZE` bytes; or a file ``keygen`` would overwrite (exit 2)."""


def keygen(path):
    """Write a new key of :data:`KEY_SIZE` random bytes to *path* (mode 0600; never over an
    existing file).  Returns *path*."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0),
                     0o600)
    except FileExistsError:
        raise KeyFileError(f"{path}: exists; a key is never overwritten (remove it first, "
                           "and give the new one to every robot)") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: {exc.strerror}") from None
    try:
        os.fchmod(fd, 0o600)            # whatever the umask left
        os.write(fd, secrets.token_bytes(KEY_SIZE))
    finally:
        os.close(fd)
    return path


def load_key(path):
    """The :data:`KEY_SIZE` bytes of the key file *path*; :class:`KeyFileError` naming the file
    and why when it cannot be used (readable by group or others: mode & 0o077)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0)
                     | getattr(os, "O_NONBLOCK", 0))      # a FIFO does not block the open
    except OSError as exc:
        raise KeyFileError(f"--key {path}: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"--key {path}: not a regular file")
        if st.st_mode & 0o077:
            raise KeyFileError(f"--key {path}: mode {stat.S_IMODE(st.st_mode):04o}, readable or "
                               f"writable by group or others; `chmod 600 {path}` (a key others "
                               "can read authenticates nobody)")
        data = os.read(fd, KEY_SIZE + 1)
    finally:
        os.close(fd)
    if len(data) != KEY_SIZE:
        size = len(data) if len(data) <= KEY_SIZE else f"more than {KEY_SIZE}"
        raise KeyFileError(f"--key {path}: {size} bytes, a key is {KEY_SIZE} "
                           "(`formation hil keygen FILE`)")
    return data


def session_key(key, robot_id, ctl_session, ctl_nonce, robot_session, robot_nonce):
    """The session key of one nonce exchange (module documentation)."""
    return hmac.digest(key, _LABEL + _IDS.pack(robot_id, ctl_session, ctl_nonce, robot_session,
                                              robot_nonce), "sha256")


def verify(key, datagram):
    """Whether the last :data:`TAG_SIZE` bytes of *datagram* are the tag of the rest."""
    return hmac.compare_digest(sign(key, datagram[:-TAG_SIZE]), bytes(datagram[-TAG_SIZE:]))


def new_nonce():
    """A random nonzero 64-bit nonce."""
    while True:
        n = int.from_bytes(os.urandom(8), "little")
        if n:
            return n


def check_key(key, hosts):
    """ValueError unless *key* (bytes or None) may be used where the link's sockets bind and
    send (*hosts*): a key of :data:`KEY_SIZE` bytes, required when a host is beyond the
    loopback (docs/hil.md, 'Authentication')."""
    if key is not None and (not isinstance(key, bytes) or len(key) != KEY_SIZE):
        raise ValueError(f"key: {KEY_SIZE} bytes (formation hil keygen)")
    beyond = [h for h in hosts if not P.is_loopback(h)]
    if key is None and beyond:
        raise ValueError(f"{beyond[0]} is beyond the loopback: the link needs --key FILE there "
                         "(`formation hil keygen FILE`, the same file for every robot and the "
                         "controller; docs/hil.md, 'Authentication')")


class Exchanges:
    """A robot's nonce exchanges with controller sessions (module documentation).

    ``current`` is the followed session's ``(our nonce, K_s)`` (None while idle).
    """

    def __init__(self, key, robot_id, robot_session):
        self.key, self.robot_id, self.robot_session = key, robot_id, robot_session
        self.table = {}              # (controller session, its nonce) -> (our nonce, K_s)
        self.current = None

    def check(self, m, data):
        """None when command *m* (its datagram *data*) is authentic, else the class it is
        counted in: ``unauthenticated`` (no AUTH), ``old_session`` (no exchange of its
        session here; a HELLO is checked under the key itself), ``bad_tag``."""
        if not m.flags & P.AUTH:
            return "unauthenticated"
        if m.flags & P.HELLO:
            key = self.key
        else:
            ex = self.table.get((m.session, m.nonce))
            if ex is None:
                return "old_session"
            key = ex[1]
        return None if verify(key, data) else "bad_tag"

    def answer(self, m):
        """The exchange of the authentic HELLO *m*: ``(our nonce, K_s)``, made at its first
        HELLO (our nonce fresh) and the same for its repetitions."""
        ident = (m.session, m.nonce)
        ex = self.table.get(ident)
        if ex is None:
            if len(self.table) >= EXCHANGES_MAX:
                old = next(i for i, e in self.table.items() if e is not self.current)
                del self.table[old]
            nonce = new_nonce()
            ex = self.table[ident] = (nonce, session_key(self.key, self.robot_id, m.session,
                                                         m.nonce, self.robot_session, nonce))
        return ex

    def follow(self, m):
        """The robot follows *m*'s session: only its exchange verifies from now on."""
        ident = (m.session, m.nonce)
        self.current = self.table[ident]
        self.table = {ident: self.current}

    def forget(self):
        """The followed session ended: no exchange is left (an old session never verifies)."""
        self.table.clear()
        self.current = None
