"""Signed files: pickles that only their writer's key opens.

(An SB3 run's checkpoint, a folder of files, is signed as one: :func:`sign_folder`.)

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
import json
import os
import secrets
from collections.abc import Mapping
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


#: The signed manifest of a folder of files (:func:`sign_folder`).
MANIFEST = "signature"


def sign_folder(
    folder: str | os.PathLike[str],
    names: list[str],
    pending: Mapping[str, bytes] | None = None,
) -> None:
    """Sign the files ``names`` of ``folder`` (an SB3 run's checkpoint: model zips, replay
    buffer pickles, state.json) with one signed manifest of their SHA-256 digests, written to
    ``folder/signature``; the files themselves stay as they are.

    :param pending: files not written yet, by name: their contents (a checkpoint's state.json,
        written last because it marks the folder complete).
    """
    folder = Path(folder)
    contents = {name: (folder / name).read_bytes() for name in names}
    contents.update(pending or {})
    digests = {name: hashlib.sha256(body).hexdigest() for name, body in contents.items()}
    (folder / MANIFEST).write_bytes(sign(json.dumps(digests, sort_keys=True).encode()))


def verified_folder(folder: str | os.PathLike[str], source: str) -> dict[str, bytes]:
    """The files of a folder signed by :func:`sign_folder`, read and checked against its
    manifest, by name: load them from these bytes (not from the files, which could change
    after the check).

    :raises UntrustedFile: if the manifest is missing, not verified by this user's key, or a
        file is missing or differs from its digest.
    """
    folder = Path(folder)
    try:
        data = (folder / MANIFEST).read_bytes()
    except FileNotFoundError:
        raise UntrustedFile(
            f"{source} is not signed (written by someone else, or before checkpoints were "
            "signed); it is not loaded, since loading it could run code from it."
        ) from None
    digests = json.loads(verified(data, source))
    files = {}
    for name, digest in digests.items():
        path = folder / name
        body = path.read_bytes() if path.is_file() else None
        if body is None or not hmac.compare_digest(hashlib.sha256(body).hexdigest(), digest):
            raise UntrustedFile(
                f"{source}: {name} is missing or changed since it was signed; not loaded."
            )
        files[name] = body
    return files


__all__ = [
    "KEY_ENV",
    "MAGIC",
    "MANIFEST",
    "UntrustedFile",
    "key_path",
    "sign",
    "sign_folder",
    "signing_key",
    "verified",
    "verified_folder",
]
