"""MAVLink 2 signing: keys read from a file, the outgoing timestamp, and the check of every
incoming frame's signature and freshness, with the accepted streams' timestamps persisted
beside the key (so that traffic captured before a restart cannot be replayed into it).

A frame is checked here before it is parsed, whatever its message id, and before anyone
learns its source (``docs/mavlink.md``, "Signing").
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import stat
import time
from pathlib import Path

from twin.hal.base import SigningError
from twin.hal.mavlink.bounded import BoundedTable
from twin.hal.mavlink.codec import CHECKSUM_LEN, HEADER_LEN_V2, IFLAG_SIGNED, SIGNATURE_LEN

__all__ = ["SigningState", "load_signing_key", "signing_timestamp_now", "SIGNING_WINDOW",
           "SIGNING_SAVE_PERIOD_S", "MAX_STREAMS", "MAX_KEY_FILE_BYTES"]

log = logging.getLogger(__name__)

_SIGNING_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing epoch
#: A stream never seen before must be at most this old, in signing units (10 us): one
#: minute, the MAVLink signing spec's window.
SIGNING_WINDOW = 60 * 100_000
#: Signing streams remembered at most (LRU eviction beyond).
MAX_STREAMS = 64
#: The longest signing key file read, bytes (a passphrase's line; a key is 32 or 64).
MAX_KEY_FILE_BYTES = 4096
#: The signing state file is rewritten at most this often, s (and on arm and close).
SIGNING_SAVE_PERIOD_S = 1.0


def signing_timestamp_now() -> int:
    """The MAVLink signing timestamp of the wall clock now, in 10 us units."""
    return int(max(time.time() - _SIGNING_EPOCH_S, 0.0) * 100_000)


def load_signing_key(path: str | os.PathLike[str]) -> bytes:
    """Read a 32-byte MAVLink signing key from a file (never from the command line).

    The file holds 64 hex digits, or exactly 32 raw bytes, or a passphrase whose SHA-256 is
    the key (MAVProxy's ``signing setup PASSPHRASE`` convention). The key is never logged.

    Raises
    ------
    SigningError
        The file is missing, unreadable, empty, not a regular file (a FIFO would block the
        read, a device stream without end) or longer than :data:`MAX_KEY_FILE_BYTES`.
    """
    p = Path(path)
    try:
        mode = p.stat().st_mode
        if not stat.S_ISREG(mode):
            raise SigningError(f"signing key file {str(p)!r} is not a regular file (a key "
                               "file holds 64 hex digits, 32 bytes or a passphrase)")
        with open(p, "rb") as f:
            raw = f.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise SigningError(f"cannot read signing key file {str(p)!r}: {exc.strerror}") from None
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise SigningError(f"signing key file {str(p)!r} is longer than {MAX_KEY_FILE_BYTES} "
                           "bytes: not a key file (64 hex digits, 32 bytes or a passphrase)")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        log.warning("signing key file %s is readable by group/others; chmod 600 it", p)
    if len(raw) == 32:
        return raw
    text = raw.strip()
    if not text:
        raise SigningError(f"signing key file {str(p)!r} is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    return hashlib.sha256(text).digest()


class SigningState:
    """Key, outgoing timestamp and accepted-stream timestamps of one signing link.

    The MAVLink signing spec asks a system to keep its last timestamp across restarts. With
    ``state_file`` this state (this side's outgoing timestamp and the last timestamp accepted
    from every stream) is loaded at start and saved on :meth:`save` (the connection calls it
    at most once a second, on arm and on close), so traffic captured before a restart cannot
    be replayed into the restarted side: the saved timestamps are the floor.

    Parameters
    ----------
    key
        32-byte secret key.
    link_id
        This side's signing link id.
    state_file
        JSON file for the persisted timestamps (None: kept in memory only).
    """

    def __init__(self, key: bytes, link_id: int, state_file: Path | None = None) -> None:
        if len(key) != 32:
            raise SigningError("a MAVLink signing key is 32 bytes")
        self.key = bytes(key)
        self.link_id = int(link_id)
        self.state_file = state_file
        self.streams: BoundedTable = BoundedTable(MAX_STREAMS)  # (link, sys, comp) -> ts
        self.tx_floor = 0
        self._saved_at = 0.0
        self._dirty = False
        if state_file is not None:
            self._load(state_file)

    @classmethod
    def beside(cls, key_file: str | os.PathLike[str], link_id: int) -> SigningState:
        """The signing state of ``key_file`` for ``link_id``, persisted beside the key as
        ``<key_file>.link<N>.json``."""
        p = Path(key_file)
        return cls(load_signing_key(p), link_id, p.with_name(f"{p.name}.link{link_id}.json"))

    def verify(self, frame: bytes | bytearray) -> bool:
        """True if ``frame`` (a whole MAVLink 2 frame) is signed with the key and newer than
        its stream's last accepted timestamp; only then is the stream's timestamp advanced."""
        if len(frame) < HEADER_LEN_V2 + CHECKSUM_LEN + SIGNATURE_LEN or \
                not frame[2] & IFLAG_SIGNED:
            return False
        sig = frame[-SIGNATURE_LEN:]
        if hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6] != sig[7:]:
            return False
        ts = int.from_bytes(sig[1:7], "little")
        stream = (sig[0], frame[5], frame[6])
        last = self.streams.get(stream)
        if last is None:
            if ts < signing_timestamp_now() - SIGNING_WINDOW:
                return False
        elif ts <= last:
            return False
        self.streams[stream] = ts
        self._dirty = True
        return True

    def next_tx(self, current: int) -> int:
        """This side's outgoing timestamp: never behind the wall clock nor the saved floor."""
        return max(current, self.tx_floor, signing_timestamp_now())

    def save(self, tx_timestamp: int, force: bool = False) -> None:
        """Write the state file (rate-limited unless ``force``)."""
        if self.state_file is None:
            return
        now = time.monotonic()
        if not force and (not self._dirty or now - self._saved_at < SIGNING_SAVE_PERIOD_S):
            return
        doc = {"link_id": self.link_id, "tx_timestamp": int(tx_timestamp),
               "streams": {f"{k[0]}:{k[1]}:{k[2]}": v for k, v in self.streams.items()}}
        tmp = self.state_file.with_name(self.state_file.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as f:
                json.dump(doc, f)
            os.replace(tmp, self.state_file)
        except OSError as exc:
            log.warning("cannot save signing state %s: %s", self.state_file, exc)
            return
        self._saved_at, self._dirty = now, False

    def _load(self, path: Path) -> None:
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            return
        except (OSError, ValueError) as exc:
            raise SigningError(f"signing state file {str(path)!r} is unreadable ({exc}); "
                               "delete it only if no captured traffic can be replayed") from None
        self.tx_floor = int(doc.get("tx_timestamp", 0)) + 1
        for k, v in dict(doc.get("streams", {})).items():
            link, sysid, comp = (int(x) for x in k.split(":"))
            self.streams[(link, sysid, comp)] = int(v)
