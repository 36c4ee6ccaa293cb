"""Signed fleet checkpoints (a FleetTrainer's, train()'s RUN/checkpoint.pt): nothing is
unpickled unless this user's key signed it."""

from __future__ import annotations

import io
import os
import pickle
import stat

import pytest
import torch as th

from highway_crosswalk.common import signing
from highway_crosswalk.training.fleet import CheckpointMismatch, FleetRun, FleetTrainer
from highway_crosswalk.training.fleet.checkpoint import sign_checkpoint
from highway_crosswalk.training.single import train

TINY = {"learning_starts": 40, "buffer_size": 400, "batch_size": 16, "random_episodes": 2,
        "epsilon_decay_end": 4, "target_update_interval": 60, "net_arch": [16]}  # fmt: skip


class _Payload:
    """Unpickling it writes a marker file: what a crafted checkpoint could do."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_sign_and_verify_round_trip_and_refusals(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(signing.KEY_ENV, str(tmp_path / "keys" / "mine.key"))
    body = b"the checkpoint's bytes"
    signed = signing.sign(body)
    assert signed.startswith(signing.MAGIC) and signing.verified(signed, "f") == body
    key = tmp_path / "keys" / "mine.key"
    assert stat.S_IMODE(key.stat().st_mode) == 0o600 and len(key.read_bytes()) == 32
    assert signing.sign(body) == signed  # the same key, not a new one per call
    with pytest.raises(signing.UntrustedFile, match="not signed"):
        signing.verified(body, "f")
    tampered = signed[:-1] + b"!"
    with pytest.raises(signing.UntrustedFile, match="does not match"):
        signing.verified(tampered, "f")
    monkeypatch.setenv(signing.KEY_ENV, str(tmp_path / "keys" / "theirs.key"))
    with pytest.raises(signing.UntrustedFile, match="does not match this user's key"):
        signing.verified(signed, "f")


def test_key_defaults_to_the_users_config_directory(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv(signing.KEY_ENV, raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    assert signing.key_path() == tmp_path / "config" / "highway-crosswalk" / "signing.key"
    signing.signing_key()
    assert stat.S_IMODE((tmp_path / "config" / "highway-crosswalk").stat().st_mode) == 0o700


def _trainer(tmp_path, checkpoint) -> FleetTrainer:
    return FleetTrainer([FleetRun("1", 0.1, seed=0, out=tmp_path / "run")], episodes=3,
                        eval_episodes=0, progress=False, checkpoint=checkpoint, overwrite=True,
                        **TINY)  # fmt: skip


def test_unsigned_or_foreign_checkpoints_are_refused_without_unpickling(tmp_path) -> None:
    marker = tmp_path / "ran"
    crafted = tmp_path / "crafted.ckpt"
    th.save({"format": 1, "payload": _Payload(str(marker))}, crafted)
    with open(tmp_path / "plain.pkl", "wb") as handle:  # a plain pickle, no torch around it
        pickle.dump(_Payload(str(marker)), handle)
    for path in (crafted, tmp_path / "plain.pkl"):
        with pytest.raises(CheckpointMismatch, match="is not signed"):
            _trainer(tmp_path, path).load_checkpoint(path)
    assert not marker.exists()


def test_a_checkpoint_resumes_and_an_earlier_unsigned_one_once_signed(tmp_path) -> None:
    checkpoint = tmp_path / "fleet.ckpt"
    trainer = _trainer(tmp_path, checkpoint)
    trainer.open_runs()
    for _ in range(30):
        trainer.step()
    trainer.save_checkpoint(checkpoint)
    assert checkpoint.read_bytes().startswith(signing.MAGIC)
    _trainer(tmp_path, checkpoint).load_checkpoint(checkpoint)  # signed by this user: loads
    # the same checkpoint as written before signing: refused until its owner signs it
    body = signing.verified(checkpoint.read_bytes(), "ckpt")
    checkpoint.write_bytes(body)
    with pytest.raises(CheckpointMismatch, match="is not signed"):
        _trainer(tmp_path, checkpoint).load_checkpoint(checkpoint)
    assert sign_checkpoint(checkpoint) is True
    assert sign_checkpoint(checkpoint) is False  # signed once only
    resumed = _trainer(tmp_path, checkpoint)
    resumed.load_checkpoint(checkpoint)
    assert resumed.runs[0].done == trainer.runs[0].done


def test_a_checkpoint_changed_after_signing_is_refused(tmp_path) -> None:
    checkpoint = tmp_path / "fleet.ckpt"
    trainer = _trainer(tmp_path, checkpoint)
    trainer.open_runs()
    trainer.step()
    trainer.save_checkpoint(checkpoint)
    data = bytearray(checkpoint.read_bytes())
    data[-10] ^= 0xFF
    checkpoint.write_bytes(bytes(data))
    with pytest.raises(CheckpointMismatch, match="does not match"):
        _trainer(tmp_path, checkpoint).load_checkpoint(checkpoint)
    assert os.environ[signing.KEY_ENV]  # the suite's own key (conftest), not the user's


# ---------------------------------------------------------------- train()'s checkpoints


def _stopped_run(out) -> None:
    """A train() setting-1 run stopped after 2 of 4 episodes, its checkpoint written."""
    train("1", 0.1, out=out, episodes=4, eval_episodes=0, select="final", progress=False,
          tensorboard=False, callback=lambda done, _: done < 2, **TINY)  # fmt: skip


def _resume(out):
    return train("1", 0.1, out=out, episodes=4, eval_episodes=0, select="final",
                 progress=False, tensorboard=False, resume=True, **TINY)  # fmt: skip


def test_a_train_checkpoint_is_signed_and_a_crafted_one_refused_unpickled(tmp_path) -> None:
    out = tmp_path / "run"
    _stopped_run(out)
    checkpoint = out / "checkpoint.pt"
    assert checkpoint.read_bytes().startswith(signing.MAGIC)
    marker = tmp_path / "ran"
    th.save({"format": 2, "payload": _Payload(str(marker))}, checkpoint)  # a crafted one
    with pytest.raises(CheckpointMismatch, match="is not signed"):
        _resume(out)
    assert not marker.exists()


def test_an_unsigned_train_checkpoint_resumes_once_its_owner_signs_it(
    tmp_path, monkeypatch
) -> None:
    out = tmp_path / "run"
    _stopped_run(out)
    checkpoint = out / "checkpoint.pt"
    checkpoint.write_bytes(signing.verified(checkpoint.read_bytes(), "ckpt"))  # as before signing
    with pytest.raises(CheckpointMismatch, match="is not signed"):
        _resume(out)
    assert sign_checkpoint(checkpoint) is True and sign_checkpoint(checkpoint) is False
    monkeypatch.setenv(signing.KEY_ENV, str(tmp_path / "theirs.key"))
    with pytest.raises(CheckpointMismatch, match="does not match this user's key"):
        _resume(out)  # someone else's key does not verify it
    monkeypatch.undo()
    assert _resume(out).finished


def test_a_signed_checkpoint_still_unpickles_only_the_fleets_own_types(tmp_path) -> None:
    """Even signed with this user's key, a checkpoint naming a global the fleet does not hold
    (here: open) is refused by the weights-only unpickler, without running it."""
    marker = tmp_path / "ran"
    buffer = io.BytesIO()
    th.save({"format": 2, "payload": _Payload(str(marker))}, buffer)
    checkpoint = tmp_path / "signed.ckpt"
    checkpoint.write_bytes(signing.sign(buffer.getvalue()))
    with pytest.raises(CheckpointMismatch):
        _trainer(tmp_path, checkpoint).load_checkpoint(checkpoint)
    assert not marker.exists()
