"""Playing an agent from the keyboard (``highway-crosswalk play``), driven by scripted key
states and by pygame events posted to the queue, on SDL's offscreen video driver."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys

import numpy as np
import pygame
import pytest

from highway_crosswalk.cli import main
from highway_crosswalk.envs.actions import AV_ACCELERATIONS, AVAction, PedestrianAction
from highway_crosswalk.envs.rendering import PEDESTRIAN_COLOR
from highway_crosswalk.evaluation.play import (
    AV_KEYS,
    Controls,
    KeyboardControls,
    PlaySession,
    human_action,
    play,
)

HOLD_SPACE = frozenset({pygame.K_SPACE})


@pytest.fixture
def session_factory():
    sessions: list[PlaySession] = []

    def factory(agent: str, **kwargs) -> PlaySession:
        kwargs = {"countdown": 0.0, "pause": 0.0, "episodes": 1, **kwargs}
        sessions.append(PlaySession(agent, **kwargs))
        return sessions[-1]

    yield factory
    for session in sessions:
        session.close()


def _post_key(key: int) -> None:
    pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=key, mod=0, unicode="", scancode=0))


# ----------------------------------------------------------------------------- key map


def test_the_av_keys_cover_the_six_accelerations() -> None:
    assert human_action("av", set()) == AVAction.COAST
    arrows = {
        pygame.K_UP: 3.0,
        pygame.K_RIGHT: 1.0,
        pygame.K_DOWN: -3.8,
        pygame.K_LEFT: -5.8,
        pygame.K_SPACE: -9.8,
    }
    for key, acceleration in arrows.items():
        assert AV_ACCELERATIONS[human_action("av", {key})] == acceleration
    numbers = [human_action("av", {getattr(pygame, f"K_{i}")}) for i in range(1, 7)]
    assert [AV_ACCELERATIONS[a] for a in numbers] == [-9.8, -5.8, -3.8, 0.0, 1.0, 3.0]
    assert {AV_KEYS[key] for key in AV_KEYS} == set(AVAction)
    # several held: the lowest acceleration wins
    assert human_action("av", {pygame.K_UP, pygame.K_DOWN}) == AVAction.BRAKE_SOFT
    assert human_action("av", {pygame.K_a}) == AVAction.COAST  # not a control key


def test_the_pedestrian_walks_while_space_is_held() -> None:
    assert human_action("pedestrian", HOLD_SPACE) == PedestrianAction.WALK
    assert human_action("pedestrian", set()) == PedestrianAction.WAIT
    assert human_action("pedestrian", {pygame.K_UP}) == PedestrianAction.WAIT


# ----------------------------------------------------------------------------- sessions


def test_holding_space_against_the_rule_av_crosses(session_factory) -> None:
    # seed 0: the rule AV slows down for a pedestrian who walks at once
    session = session_factory("pedestrian", seed=0)
    ticks = 0
    while session.tick(Controls(HOLD_SPACE)):
        ticks += 1
    env = session.env
    assert env.pedestrian.arrived and not env.collision
    assert env.pedestrian_time_to_goal is not None and env.av.arrived
    assert [o.label for o in session.outcomes] == ["both arrived"]
    assert session.outcomes[0].steps == ticks  # no countdown: one step per tick
    assert not session.result().quit


def test_the_av_keeps_its_speed_without_a_key_and_slows_with_down(session_factory) -> None:
    session = session_factory("av", seed=1)
    env = session.env
    speed = env.av.speed
    for _ in range(3):
        assert session.tick(Controls())
        assert env.last_actions["av"] == AVAction.COAST
        assert env.av.acceleration == 0.0
        assert env.av.speed == pytest.approx(speed)
    for _ in range(3):
        assert session.tick(Controls(frozenset({pygame.K_DOWN})))
        assert env.last_actions["av"] == AVAction.BRAKE_SOFT
        assert env.av.speed == pytest.approx(speed - 0.38)
        speed = env.av.speed


def test_countdown_restart_and_quit(session_factory) -> None:
    session = session_factory("pedestrian", countdown=0.3, episodes=2)
    env = session.env
    start = env.pedestrian.position.copy()
    assert session.banner() is not None and session.banner()[0] == "ready... 1"
    for _ in range(3):  # the countdown: nothing moves
        assert session.tick(Controls(HOLD_SPACE))
    assert env.steps == 0 and session.phase == "ready"
    for _ in range(5):
        session.tick(Controls(HOLD_SPACE))
    assert env.steps == 5 and not np.allclose(env.pedestrian.position, start)
    assert session.tick(Controls(restart=True))  # the same scene again, not counted
    assert env.steps == 0 and np.allclose(env.pedestrian.position, start)
    assert session.outcomes == [] and session.episode == 0
    assert not session.tick(Controls(quit=True))
    assert session.result().quit and not session.tick(Controls())


def test_episodes_follow_each_other_with_the_outcome_shown(session_factory) -> None:
    session = session_factory("pedestrian", episodes=2, pause=0.2)
    while session.phase != "over":
        session.tick(Controls(HOLD_SPACE))
    assert session.banner() == ("BOTH ARRIVED", (30, 140, 60))
    assert "1 of 2" in session.status_lines()[1]
    assert "0 collisions, 1 both arrived, 0 timeouts" in session.status_lines()[1]
    session.tick(Controls())
    session.tick(Controls())
    assert session.phase == "over"  # two ticks of pause
    session.tick(Controls())
    assert session.phase == "ready" and session.episode == 1 and session.env.steps == 0
    while session.tick(Controls()):  # the second episode: the pedestrian waits, the AV passes
        pass
    result = session.result()
    assert len(result.episodes) == 2 and not result.quit
    assert result.episodes[0].seed != result.episodes[1].seed


def test_bad_session_arguments() -> None:
    with pytest.raises(ValueError, match="agent"):
        PlaySession("car")
    with pytest.raises(ValueError, match="episodes"):
        PlaySession("av", episodes=0)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        PlaySession("av", "nowhere.zip")


# ----------------------------------------------------------------------------- the window


def test_the_window_shows_the_scene_the_strip_and_the_outcome() -> None:
    frames: list[np.ndarray] = []

    def hold_space_and_look() -> Controls:
        frames.append(pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1))
        return Controls(HOLD_SPACE)

    result = play(
        "pedestrian",
        controls=hold_space_and_look,
        realtime=False,
        countdown=0.2,
        pause=0.3,
        episodes=1,
        seed=0,
        size=(600, 200),
    )
    assert [o.label for o in result.episodes] == ["both arrived"]
    first, last = frames[0], frames[-1]
    assert first.shape[1] == 600 and first.shape[0] > 200  # the scene, then the key strip
    for frame in (first, last):
        assert frame.std() > 20  # not black, not blank
        assert np.all(frame == PEDESTRIAN_COLOR, axis=-1).any()  # the pedestrian is drawn
        assert (frame[200:] > 150).any()  # the strip's text
    assert np.all(last == (30, 140, 60), axis=-1).sum() > 500  # the outcome's banner
    assert not pygame.display.get_init()  # the window is closed


def test_posted_key_events_drive_the_keyboard_controls() -> None:
    keyboard = KeyboardControls()
    ticks = itertools.count()

    def press_space_once() -> Controls:
        # posted once the window is open (opening it posts focus events of its own)
        if next(ticks) == 0:
            _post_key(pygame.K_SPACE)  # pressed and held: the pedestrian walks to its goal
        return keyboard()

    result = play("pedestrian", controls=press_space_once, realtime=False, countdown=0.0,
                  pause=0.0, episodes=1, seed=0)  # fmt: skip
    assert [o.label for o in result.episodes] == ["both arrived"]


def test_a_key_released_within_a_tick_counts_for_that_tick() -> None:
    pygame.display.init()
    keyboard = KeyboardControls()
    pygame.event.clear()
    _post_key(pygame.K_DOWN)
    pygame.event.post(pygame.event.Event(pygame.KEYUP, key=pygame.K_DOWN, mod=0, scancode=0))
    _post_key(pygame.K_UP)
    _post_key(pygame.K_r)
    controls = keyboard()
    assert controls.held == {pygame.K_DOWN, pygame.K_UP} and controls.restart
    assert not controls.quit
    assert keyboard().held == {pygame.K_UP}  # still held
    pygame.event.post(pygame.event.Event(pygame.KEYUP, key=pygame.K_UP, mod=0, scancode=0))
    assert keyboard().held == frozenset()
    pygame.display.quit()


def test_scripted_key_states_and_their_end() -> None:
    script = itertools.chain(itertools.repeat(HOLD_SPACE, 3), [frozenset()])
    result = play("pedestrian", controls=script, realtime=False, countdown=0.0, episodes=1)
    assert result.quit and result.episodes == ()  # the script ran out: the session quits


# ----------------------------------------------------------------------------- the command


@pytest.mark.parametrize("event", ["escape", "close"])
def test_escape_or_closing_the_window_ends_with_exit_0(capsys, event) -> None:
    pygame.display.init()
    pygame.event.clear()
    if event == "escape":
        _post_key(pygame.K_ESCAPE)
    else:
        pygame.event.post(pygame.event.Event(pygame.QUIT))
    assert main(["play", "--as", "pedestrian", "--seed", "3", "--episodes", "2"]) == 0
    captured = capsys.readouterr()
    assert "Played 0 episode(s) as the pedestrian against the rule best_response (quit)" in (
        captured.out
    )
    assert not pygame.display.get_init()


def test_playing_against_a_pretrained_agent(capsys) -> None:
    pygame.display.init()
    pygame.event.clear()
    _post_key(pygame.K_ESCAPE)
    assert main(["play", "--as", "pedestrian", "--against", "setting-1_ped-0.0"]) == 0
    assert "against setting-1_ped-0.0 (quit)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["play", "--as", "car"], "--as"),
        (["play"], "--as"),
        (["play", "--as", "av", "--against", "no-such-agent"], "no-such-agent"),
        (["play", "--as", "av", "--against", "setting-1_ped-0.0"], "no pedestrian model"),
        (["play", "--as", "av", "--av-model", "av.zip"], "--av-model"),
        (["play", "--as", "pedestrian", "--av-model", "nowhere.zip"], "nowhere.zip"),
        (["play", "--as", "av", "--ped-noise", "-1"], "--ped-noise"),
        (["play", "--as", "av", "--episodes", "0"], "--episodes"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(capsys, argv, fragment) -> None:
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "error" in lines[0] and fragment in lines[0]
    assert captured.out == ""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the check is Linux's")
def test_without_a_display_it_is_a_one_line_error() -> None:
    screen = ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")
    env = {k: v for k, v in os.environ.items() if k not in screen}
    proc = subprocess.run(
        [sys.executable, "-m", "highway_crosswalk.cli", "play", "--as", "av"],
        capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "display" in lines[0], proc.stderr


# ------------------------------------------------------------ highway-env's manual_control


def _key_event(kind: int, key: int) -> None:
    pygame.event.post(pygame.event.Event(kind, key=key, mod=0, unicode="", scancode=0))


def test_manual_control_drives_the_av_from_the_keys_held(make_env) -> None:
    env = make_env("crosswalk-v0", manual_control=True, render_mode="human")
    env.reset(seed=0)
    _key_event(pygame.KEYDOWN, pygame.K_LEFT)
    _, _, _, _, info = env.step(int(AVAction.ACCELERATE))  # step's action is not used
    assert info["av_action"] == AVAction.BRAKE
    _, _, _, _, info = env.step(None)  # still held
    assert info["av_action"] == AVAction.BRAKE
    _key_event(pygame.KEYUP, pygame.K_LEFT)
    _, _, _, _, info = env.step(None)
    assert info["av_action"] == AVAction.COAST


@pytest.mark.slow
def test_manual_control_walks_the_pedestrian_to_its_goal(make_env) -> None:
    env = make_env("crosswalk-pedestrian-v0", manual_control=True, render_mode="human",
                   av_policy=_Brake())  # fmt: skip
    env.reset(seed=0)
    _key_event(pygame.KEYDOWN, pygame.K_SPACE)
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(int(PedestrianAction.WAIT))
    assert terminated and info["pedestrian_arrived"] and not info["collision"]


def test_manual_control_is_refused_where_it_cannot_work(make_env) -> None:
    with pytest.raises(ValueError, match="manual_control' needs render_mode='human'"):
        make_env("crosswalk-v0", manual_control=True, render_mode="rgb_array")
    with pytest.raises(ValueError, match="manual_control' drives one agent"):
        make_env("crosswalk-multi-agent-v0", manual_control=True, render_mode="human")
    with pytest.raises(ValueError, match="manual_control' drives one agent"):
        make_env("crosswalk-v0", manual_control=True, render_mode="human",
                 action={"type": "ContinuousAction", "lateral": False})  # fmt: skip
    env = make_env("crosswalk-v0")
    with pytest.raises(ValueError, match="needs render_mode='human'"):
        env.reset(options={"config": {"manual_control": True}})


class _Brake:
    """An AV policy that always brakes hard (SB3's predict signature)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.asarray(int(AVAction.BRAKE_HARD)), state
