"""CURVE keys for the robot link: only the workstation drives the robot.

ZeroMQ's CURVE (``zmq.auth``) encrypts both sockets of the link and authenticates the peers:
the robot serves with its secret key and accepts a connection only from a client whose public
key is listed (the ZAP handler of ``zmq.auth.thread.ThreadAuthenticator``); the workstation
connects with its own key pair and the robot's public key. Without keys, or with another pair,
the handshake never completes: nothing is delivered either way, the state stream included.

``humi deploy keys --out DIR`` writes, in pyzmq's certificate format::

    DIR/robot.key             robot public key         (workstation needs it)
    DIR/robot.key_secret      robot key pair           (robot only)
    DIR/workstation.key       workstation public key
    DIR/workstation.key_secret  workstation key pair   (workstation only)
    DIR/allowed/workstation.key the public keys the robot accepts (robot)

``--keys DIR`` on either node reads the files it needs. Rotation: write a new DIR, copy it,
restart both nodes; a key removed from ``allowed/`` is refused from the robot's next start.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from humi.errors import InputError, OutputError

ROBOT, WORKSTATION = "robot", "workstation"


def create_keys(out: str | Path) -> Path:
    """Write a robot and a workstation certificate pair (and the allowed list) into ``out``."""
    import zmq.auth

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    existing = [str(p.relative_to(out)) for p in out.rglob("*.key*")] if out.is_dir() else []
    if existing:
        raise InputError(f"{out}: already holds keys ({', '.join(sorted(existing))}); write new "
                        "keys to a new folder (rotating keys never overwrites the old ones)")
    out.mkdir(parents=True, exist_ok=True)
    for name in (ROBOT, WORKSTATION):
        _, secret = zmq.auth.create_certificates(str(out), name)
        os.chmod(secret, 0o600)
    (out / "allowed").mkdir(exist_ok=True)
    shutil.copy(out / f"{WORKSTATION}.key", out / "allowed" / f"{WORKSTATION}.key")
    return out


def _load_pair(path: Path) -> tuple[bytes, bytes]:
    import zmq.auth

    if not path.is_file():
        raise InputError(f"{path}: missing (write keys with `humi deploy keys --out DIR`)")
    try:
        public, secret = zmq.auth.load_certificate(str(path))
    except (ValueError, OSError) as exc:
        raise InputError(f"{path}: not a ZeroMQ certificate ({exc})") from None
    if secret is None:
        raise InputError(f"{path}: holds no secret key")
    return public, secret


def _load_public(path: Path) -> bytes:
    import zmq.auth

    if not path.is_file():
        raise InputError(f"{path}: missing (write keys with `humi deploy keys --out DIR`)")
    try:
        return zmq.auth.load_certificate(str(path))[0]
    except (ValueError, OSError) as exc:
        raise InputError(f"{path}: not a ZeroMQ certificate ({exc})") from None


@dataclass(frozen=True)
class RobotKeys:
    public: bytes
    secret: bytes
    allowed: frozenset[bytes]
    """Z85 public keys of the workstations the robot accepts."""

    @classmethod
    def load(cls, directory: str | Path) -> RobotKeys:
        directory = Path(directory)
        public, secret = _load_pair(directory / f"{ROBOT}.key_secret")
        allowed = frozenset(_load_public(p) for p in sorted((directory / "allowed").glob("*.key")))
        if not allowed:
            raise InputError(f"{directory / 'allowed'}: lists no workstation key; the robot would "
                            "accept nobody")
        return cls(public, secret, allowed)


@dataclass(frozen=True)
class WorkstationKeys:
    public: bytes
    secret: bytes
    robot: bytes
    """The robot's public key."""

    @classmethod
    def load(cls, directory: str | Path) -> WorkstationKeys:
        directory = Path(directory)
        public, secret = _load_pair(directory / f"{WORKSTATION}.key_secret")
        return cls(public, secret, _load_public(directory / f"{ROBOT}.key"))


class _AllowList:
    """The ZAP callback: a listed key passes, any other is refused and reported."""

    def __init__(self, allowed: frozenset[bytes], refused: Callable[[str], None]) -> None:
        self.allowed, self.refused = allowed, refused

    def callback(self, domain: str, key: bytes) -> bool:
        if key in self.allowed:
            return True
        self.refused(f"unknown CURVE key {key.decode('ascii', 'replace')}")
        return False


def start_authenticator(context, keys: RobotKeys, refused: Callable[[str], None]):
    """A running ZAP authenticator on ``context`` that accepts only ``keys.allowed``."""
    from zmq.auth.thread import ThreadAuthenticator

    auth = ThreadAuthenticator(context)
    auth.start()
    auth.configure_curve_callback(domain="*", credentials_provider=_AllowList(keys.allowed,
                                                                              refused))
    return auth


def serve_curve(socket, keys: RobotKeys) -> None:
    socket.curve_secretkey = keys.secret
    socket.curve_publickey = keys.public
    socket.curve_server = True


def connect_curve(socket, keys: WorkstationKeys) -> None:
    socket.curve_secretkey = keys.secret
    socket.curve_publickey = keys.public
    socket.curve_serverkey = keys.robot
