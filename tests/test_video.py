"""Episode videos (highway_crosswalk.evaluation.video and `highway-crosswalk video`): frame
counts read back from the files, frames that are not blank, MP4 and GIF, errors."""

from __future__ import annotations

import os
import subprocess
import sys

import imageio.v2 as imageio_v2
import imageio.v3 as iio
import numpy as np
import pytest

from highway_crosswalk import AVAction, PedestrianAction
from highway_crosswalk.cli import main
from highway_crosswalk.common.rundir import read_run
from highway_crosswalk.envs.rendering import BANNER_COLOR, PEDESTRIAN_COLOR
from highway_crosswalk.evaluation.evaluator import evaluate
from highway_crosswalk.evaluation.video import record_video, video_format


class Constant:
    """A policy that always answers ``action`` (SB3's predict, batched)."""

    def __init__(self, action: int) -> None:
        self.action = int(action)

    def predict(self, obs, deterministic: bool = True):
        obs = np.asarray(obs)
        return np.full(obs.shape[0] if obs.ndim == 2 else (), self.action), None


#: A pedestrian stepping from the right curb straight into the accelerating AV's lane.
COLLISION_CONFIG = {"initial_ttc_range": (0.8, 0.8), "sides": ("right",)}


def read_gif(path) -> np.ndarray:
    return iio.imread(path, index=None)


def read_mp4(path) -> tuple[np.ndarray, dict]:
    reader = imageio_v2.get_reader(os.fspath(path), format="FFMPEG")
    try:
        meta = reader.get_meta_data()
        frames = np.stack([frame for frame in reader.iter_data()])
    finally:
        reader.close()
    return frames, meta


def assert_not_blank(frame: np.ndarray) -> None:
    assert frame.any(), "the frame is all black"
    assert frame.std() > 20
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 30


def has_colour(frame: np.ndarray, colour, tolerance: int) -> bool:
    diff = np.abs(frame[..., :3].astype(np.int16) - np.array(colour))
    return bool(np.all(diff <= tolerance, axis=-1).sum() >= 4)


@pytest.fixture(scope="module")
def gif_video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "x.gif"
    return record_video(path, setting="X", ped_noise=0.3, episodes=2, seed=3, progress=False)


def test_gif_frame_count_equals_steps_plus_reset_frames(gif_video) -> None:
    frames = read_gif(gif_video.path)
    steps = [e.steps for e in gif_video.episodes]
    assert all(s > 0 for s in steps)
    assert gif_video.frames_per_episode == tuple(s + 1 for s in steps)
    assert frames.shape[0] == sum(steps) + len(steps) == gif_video.total_frames
    assert frames.shape[1:3] == (200, 600)
    assert gif_video.frame_size == (600, 200)


def test_video_episodes_are_evaluations_first_episodes(gif_video) -> None:
    """Same seeds as evaluate(): the same episodes, step counts and outcomes."""
    result = evaluate("X", ped_noise=0.3, episodes=2, seed=3, progress=False, batch_size=1)
    assert result.env_steps == sum(e.steps for e in gif_video.episodes)
    for i, episode in enumerate(gif_video.episodes):
        assert episode.collision == bool(result.collided[i])
        assert episode.timeout == bool(result.timed_out[i])
        if episode.av_time_to_goal is None:
            assert np.isnan(result.av_durations[i])
        else:
            assert episode.av_time_to_goal == pytest.approx(result.av_durations[i])
        if episode.pedestrian_time_to_goal is None:
            assert np.isnan(result.ped_durations[i])
        else:
            assert episode.pedestrian_time_to_goal == pytest.approx(result.ped_durations[i])


def test_gif_frames_are_not_blank_and_move(gif_video) -> None:
    frames = read_gif(gif_video.path)[..., :3]
    assert (frames.reshape(len(frames), -1).std(axis=1) > 20).all(), "a blank frame"
    for frame in frames[:: max(1, len(frames) // 10)]:
        assert_not_blank(frame)
    for frame in frames[::5]:
        assert has_colour(frame, PEDESTRIAN_COLOR, tolerance=12), "no pedestrian in a frame"
    # the HUD's clock changes every step: no two consecutive frames are equal
    changed = np.any(frames[1:] != frames[:-1], axis=(1, 2, 3))
    assert changed.all()


def test_mp4_frame_count_codec_and_content(tmp_path) -> None:
    result = record_video(tmp_path / "x.mp4", setting="X", episodes=2, seed=1, progress=False)
    frames, meta = read_mp4(result.path)
    assert frames.shape[0] == result.total_frames == sum(e.steps + 1 for e in result.episodes)
    assert frames.shape[1:] == (200, 600, 3)
    assert meta["codec"] == "h264"
    assert meta["pix_fmt"].startswith("yuv420p")
    assert meta["fps"] == pytest.approx(10.0)
    for frame in frames[:: max(1, len(frames) // 10)]:
        assert_not_blank(frame)
        assert has_colour(frame, PEDESTRIAN_COLOR, tolerance=40)


def test_mp4_odd_frame_size_is_padded_to_even(tmp_path) -> None:
    result = record_video(
        tmp_path / "odd.MP4",
        episodes=1,
        progress=False,
        env_config={"screen_width": 301, "screen_height": 151},
    )
    frames, _ = read_mp4(result.path)
    assert result.frame_size == (302, 152)
    assert frames.shape == (result.total_frames, 152, 302, 3)


def test_collision_banner_and_models_as_objects(tmp_path) -> None:
    result = record_video(
        tmp_path / "crash.gif",
        setting="2",
        av_model=Constant(AVAction.ACCELERATE),
        ped_model=Constant(PedestrianAction.WALK),
        episodes=1,
        progress=False,
        env_config=COLLISION_CONFIG,
    )
    (episode,) = result.episodes
    assert episode.collision and episode.label == "collision"
    frames = read_gif(result.path)[..., :3]
    assert frames.shape[0] == episode.steps + 1
    assert has_colour(frames[-1], BANNER_COLOR, tolerance=10)
    assert not has_colour(frames[0], BANNER_COLOR, tolerance=10)


@pytest.mark.parametrize("name", ["x.avi", "x.webm", "x", "x.gif.png"])
def test_bad_suffix_is_a_clear_error_and_writes_nothing(tmp_path, name) -> None:
    with pytest.raises(ValueError, match=r"allowed: \.mp4 .*\.gif"):
        record_video(tmp_path / name, progress=False)
    assert list(tmp_path.iterdir()) == []
    assert video_format("A.GIF") == ".gif"


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"setting": "1"}, "needs a trained av model"),
        ({"setting": "X", "av_model": Constant(0)}, "must not be given"),
        ({"episodes": 0}, "episodes must be a positive integer"),
        ({"ped_noise": -0.1}, "ped_noise must be a finite number"),
        ({"seed": -1}, "seed must be a non-negative integer"),
        ({"fps": 0}, "fps must be a number"),
        ({"env_config": {"controlled": "av"}}, "env_config must not set"),
    ],
)
def test_bad_arguments(tmp_path, kwargs, fragment) -> None:
    with pytest.raises(ValueError, match=fragment):
        record_video(tmp_path / "x.gif", progress=False, **kwargs)
    assert not (tmp_path / "x.gif").exists()


# ----------------------------------------------------------------------------- CLI


def test_cli_subprocess_writes_gif(tmp_path) -> None:
    out = tmp_path / "cli.gif"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "highway_crosswalk.cli",
            "video",
            "--setting",
            "x",
            "--episodes",
            "1",
            "--seed",
            "2",
            "--ped-noise",
            "0.2",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "SDL_VIDEODRIVER": "offscreen"},
    )
    assert proc.returncode == 0, proc.stderr
    assert f"Wrote {out}" in proc.stdout
    assert "episode 0:" in proc.stdout
    frames = read_gif(out)
    expected = record_video(
        tmp_path / "same.gif", setting="X", ped_noise=0.2, episodes=1, seed=2, progress=False
    )
    assert frames.shape[0] == expected.total_frames


def test_cli_bad_suffix_subprocess_is_one_line(tmp_path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "highway_crosswalk.cli",
            "video",
            "--setting",
            "X",
            "--out",
            str(tmp_path / "x.avi"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    errors = [line for line in proc.stderr.splitlines() if "error:" in line and "XDG" not in line]
    assert len(errors) == 1 and "unknown suffix '.avi'" in errors[0]
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (
            ["video", "--out", "x.gif"],
            "one of the arguments --run --setting --pretrained is required",
        ),
        (["video", "--run", "r", "--setting", "X", "--out", "x.gif"], "not allowed with"),
        (["video", "--setting", "X"], "--out"),
        (["video", "--run", "/nonexistent/run", "--out", "x.gif"], "does not exist"),
    ],
)
def test_cli_usage_errors(capsys, argv, fragment) -> None:
    assert main(argv) == 2
    assert fragment in capsys.readouterr().err


@pytest.fixture(scope="module")
def setting2_run(tmp_path_factory):
    """A (one-episode) setting-2 training run: config.json, av.zip, pedestrian.zip."""
    from highway_crosswalk.training.single import train

    run = tmp_path_factory.mktemp("run") / "run"
    train(
        "2",
        ped_noise=0.2,
        av_noise=0.1,
        seed=0,
        episodes=1,
        out=run,
        progress=False,
        eval_episodes=0,
        tensorboard=False,
        select="final",
    )
    return run


def test_cli_video_of_a_training_run(setting2_run, tmp_path, capsys) -> None:
    models = read_run(setting2_run)
    assert (models.setting.name, models.ped_noise, models.av_noise) == ("2", 0.2, 0.1)
    assert models.ped_model is not None and models.ped_model.name == "pedestrian.zip"
    out = tmp_path / "run.mp4"
    code = main(
        ["video", "--run", str(setting2_run), "--episodes", "1", "--out", str(out), "--no-progress"]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert "setting 2, alpha_ped=0.2, alpha_AV=0.1" in printed
    frames, _ = read_mp4(out)
    n_frames = int(printed.split("(")[1].split(" frames")[0])
    assert frames.shape[0] == n_frames
    assert_not_blank(frames[0])
    # --run takes the run's own models: --av-model is a usage error
    assert (
        main(["video", "--run", str(setting2_run), "--av-model", "m.zip", "--out", str(out)]) == 2
    )


def test_run_without_models_is_a_clear_error(setting2_run, tmp_path) -> None:
    run = tmp_path / "partial"
    run.mkdir()
    (run / "config.json").write_text((setting2_run / "config.json").read_text())
    (run / "av.zip").write_bytes((setting2_run / "av.zip").read_bytes())
    with pytest.raises(ValueError, match="without pedestrian.zip"):
        read_run(run)


def test_cli_refuses_to_replace_an_existing_video_without_force(tmp_path, capsys) -> None:
    from highway_crosswalk.cli import main

    out = tmp_path / "taken.gif"
    out.write_bytes(b"someone's video")
    argv = ["video", "--setting", "X", "--episodes", "1", "--out", str(out), "--no-progress"]
    assert main(argv) == 2
    assert "--force" in capsys.readouterr().err and out.read_bytes() == b"someone's video"
    assert main([*argv, "--force"]) == 0 and read_gif(out).shape[0] > 1
    assert main([*argv[:-3], "--out", str(tmp_path), "--force"]) == 2  # a directory: never
    assert "not a file" in capsys.readouterr().err
