"""Signed files: pickles that only their writer's key opens.

A fleet checkpoint is a pickle of the fleet's objects (networks, replay buffers, environments
mid-episode), and unpickling a file runs whatever it names. So the writer signs the file with
an HMAC-SHA256 under a key only the user holds, and the reader refuses, before it unpickles
anything, a file whose signature its key does not verify: a file from someone else, one
changed since, or one written before files were signed.

The key is 32 random bytes in a file of its own, created on first use with mode 0600:
``$HIGHWAY_CROSSWALK_KEY`` where that is set, else
``$XDG_CONFIG_HOME/highway-crosswalk/signing.key`` (``~/.config/...`` by default). Processes
that resume each other's checkpoints (``tune`` workers on several machines) share it: point
``HIGHWAY_CROSSWALK_KEY`` at one copy.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from pathlib import Path

#: Environment variable naming the key file.
KEY_ENV = "HIGHWAY_CROSSWALK_KEY"
#: What a signed file starts with; the 32-byte signature follows, then the body.
MAGIC = b"highway-crosswalk signed v1\n"
_DIGEST = hashlib.sha256
_SIGNATURE_BYTES = _DIGEST().digest_size


class UntrustedFile(ValueError):
    """A file whose signature this user's key does not verify (or that carries none)."""


def key_path() -> Path:
    """Where this user's signing key is (see the module docstring)."""
    if os.environ.get(KEY_ENV):
        return Path(os.environ[KEY_ENV]).expanduser()
    config = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(config) / "highway-crosswalk" / "signing.key"


def signing_key() -> bytes:
    """This user's key, created (mode 0600, in a directory of mode 0700) if there is none."""
    path = key_path()
    if not path.is_file():
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        try:  # O_EXCL: of two processes creating it at once, one writes, both read it
            descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            pass
        else:
            with os.fdopen(descriptor, "wb") as handle:
                handle.write(secrets.token_bytes(32))
    key = path.read_bytes()
    if len(key) < 16:
        raise UntrustedFile(f"The signing key {str(path)!r} is too short ({len(key)} bytes).")
    return key


def sign(body: bytes) -> bytes:
    """``body`` as a signed file's bytes: :data:`MAGIC`, the signature, the body."""
    return MAGIC + hmac.new(signing_key(), body, _DIGEST).digest() + body


def verified(data: bytes, source: str) -> bytes:
    """The body of the signed file ``data`` (named ``source`` in errors).

    :raises UntrustedFile: if it carries no signature or one this user's key does not verify.
    """
    if not data.startswith(MAGIC):
        raise UntrustedFile(
            f"{source} is not signed (written by someone else, or before checkpoints were "
            "signed); it is not loaded, since loading it could run code from it."
        )
    start = len(MAGIC) + _SIGNATURE_BYTES
    signature, body = data[len(MAGIC) : start], data[start:]
    if not hmac.compare_digest(signature, hmac.new(signing_key(), body, _DIGEST).digest()):
        raise UntrustedFile(
            f"{source}'s signature does not match this user's key ({str(key_path())!r}): "
            "written with another key, or changed since; it is not loaded."
        )
    return body


__all__ = ["KEY_ENV", "MAGIC", "UntrustedFile", "key_path", "sign", "signing_key", "verified"]
