"""Play one agent from the keyboard against a rule or a trained opponent, in real time.

A :class:`PlaySession` runs episodes of the multi-agent environment (``controlled="both"``,
the evaluation margin eta = 0.5 m): at each tick of 0.1 s (the env's policy frequency) the
player's held keys give their agent's action, the opponent's policy acts on its own noisy
observation, and the env steps once. :func:`play` shows the session in a pygame window: the
env's frame with its heads-up display (rendered offscreen, ``render_mode="rgb_array"``), a
countdown before each episode, the outcome after it, and a strip below with the key map and
the running tally. The session reads its input from a :data:`ControlSource`, one
:class:`Controls` per tick: the keyboard by default (:class:`KeyboardControls`), or a script
(:func:`scripted_controls`), so that tests drive it without a person.

Keys (``pygame.K_*``):

| who | key | action |
| --- | --- | --- |
| pedestrian | SPACE held / released | walk / wait |
| AV | UP, RIGHT, no key, DOWN, LEFT, SPACE | +3, +1, 0, -3.8, -5.8, -9.8 m/s^2 |
| AV | 1, 2, 3, 4, 5, 6 (also on the keypad) | -9.8, -5.8, -3.8, 0, +1, +3 m/s^2 |
| both | R / ESC or closing the window | restart the episode / quit |

With several AV keys held the lowest acceleration wins. Episode ``i`` is reset with
:func:`~highway_crosswalk.evaluation.evaluator.episode_seed` (seed, i), as in ``evaluate``;
a restart replays the same scene and the interrupted try is not counted.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pygame

from highway_crosswalk.common.checks import check_noise, check_positive_int, check_seed
from highway_crosswalk.envs.actions import (
    AGENTS,
    check_agent,
    check_policy_actions,
    check_policy_space,
)
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.keyboard import AV_KEYS, WALK_KEY, HeldKeys, human_action
from highway_crosswalk.envs.rules import make_rule
from highway_crosswalk.envs.settings import PAPER_AV_NOISE, get_setting
from highway_crosswalk.evaluation.evaluator import Policy, PolicyLike, episode_seed, load_policy
from highway_crosswalk.evaluation.video import EpisodeOutcome

#: Restarts the episode in progress.
RESTART_KEY = pygame.K_r
#: Ends the session (closing the window does too).
QUIT_KEY = pygame.K_ESCAPE
#: The key map as the window's strip shows it, by the player's agent.
KEY_HELP = {
    "pedestrian": "hold SPACE: walk, release: wait   R: restart   ESC: quit",
    "av": "UP +3  RIGHT +1  none 0  DOWN -3.8  LEFT -5.8  SPACE -9.8 m/s^2 (or 1-6)   "
    "R: restart   ESC: quit",
}
#: Seconds of the countdown before each episode, and of the outcome shown after it.
DEFAULT_COUNTDOWN = 2.0
DEFAULT_PAUSE = 2.0
#: Default size of the scene in the window [px] (the key strip comes below it).
DEFAULT_SIZE = (900, 300)

_OUTCOME_COLORS = {
    "collision": (200, 25, 25),
    "both arrived": (30, 140, 60),
    "timeout": (205, 130, 0),
}
_STRIP_COLOR = (24, 24, 28)
_TEXT_COLOR = (240, 240, 240)
_STRIP_FONT_SIZE = 18
_BANNER_FONT_SIZE = 44
_PADDING = 4


@dataclass(frozen=True)
class Controls:
    """The player's input during one tick.

    :param held: the keys (``pygame.K_*``) down during the tick.
    :param restart: restart the episode in progress (R).
    :param quit: end the session (ESC, or the window closed).
    """

    held: frozenset[int] = frozenset()
    restart: bool = False
    quit: bool = False


#: What a session reads once per tick: a callable returning that tick's :class:`Controls`.
ControlSource = Callable[[], Controls]


class KeyboardControls:
    """A :data:`ControlSource` that reads pygame's event queue: KEYDOWN / KEYUP keep the
    held keys, ESC and QUIT end, R restarts. A key pressed and released within one tick
    still counts as held for that tick."""

    def __init__(self) -> None:
        self._keys = HeldKeys()

    def __call__(self) -> Controls:
        restart = quit_ = False
        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                quit_ = True
            elif event.type == pygame.KEYDOWN and event.key == QUIT_KEY:
                quit_ = True
            elif event.type == pygame.KEYDOWN and event.key == RESTART_KEY:
                restart = True
            else:
                self._keys.handle(event)
        return Controls(self._keys.read(), restart, quit_)


def scripted_controls(script: Iterable[Controls | Collection[int]]) -> ControlSource:
    """A :data:`ControlSource` that plays ``script``, one item per tick: a :class:`Controls`
    or the collection of keys held; once the script is over it quits."""
    items = iter(script)

    def next_controls() -> Controls:
        item = next(items, None)
        if item is None:
            return Controls(quit=True)
        return item if isinstance(item, Controls) else Controls(frozenset(item))

    return next_controls


@dataclass(frozen=True)
class PlayResult:
    """How a session went.

    :param agent: the player's agent, 'av' or 'pedestrian'.
    :param opponent: how the window named the opponent.
    :param episodes: the finished episodes' outcomes, in order (a restarted try is not one).
    :param quit: whether the player quit before the last episode ended.
    """

    agent: str
    opponent: str
    episodes: tuple[EpisodeOutcome, ...]
    quit: bool

    def count(self, label: str) -> int:
        """Episodes with the outcome ``label``: 'collision', 'both arrived' or 'timeout'."""
        return sum(outcome.label == label for outcome in self.episodes)

    def tally(self) -> str:
        """'1 collision, 2 both arrived, 0 timeouts' over the finished episodes."""
        collisions, timeouts = self.count("collision"), self.count("timeout")
        return (
            f"{collisions} collision{'s' * (collisions != 1)}, "
            f"{self.count('both arrived')} both arrived, {timeouts} timeout{'s' * (timeouts != 1)}"
        )

    def summary(self) -> str:
        """One line: who played against what, the episodes finished and their tally."""
        ended = " (quit)" if self.quit else ""
        return (
            f"Played {len(self.episodes)} episode(s) as the {self.agent} against "
            f"{self.opponent}{ended}: {self.tally()}"
        )


class PlaySession:
    """Episodes of a player against an opponent, advanced one tick (0.1 s) at a time.

    A tick in the countdown or the outcome pause only counts down; a tick of a running
    episode steps the env once. :meth:`draw` paints the current state onto a surface of
    :attr:`size`.

    :param agent: the player's agent: 'pedestrian' or 'av'.
    :param opponent: the other agent's policy: None or 'rules' (its rule of setting X: the
        AV's best response, the pedestrian's TTC rule), a model path (loaded with
        :func:`~highway_crosswalk.evaluation.evaluator.load_policy`, nothing unpickled unless
        ``trust_models``), or an object with SB3's ``predict``.
    :param opponent_label: how the window names the opponent (default: from ``opponent``).
    :param ped_noise: alpha_ped, the pedestrian's observation noise (default 0).
    :param av_noise: alpha_AV, the AV's observation noise (default 0.05, the paper's).
    :param episodes: episodes to play (default 5).
    :param seed: episode i is reset with ``episode_seed(seed, i)`` (default 0).
    :param countdown: seconds shown before each episode starts (default 2).
    :param pause: seconds the outcome is shown after each episode (default 2).
    :param size: (width, height) of the scene [px] (default 900 x 300).
    :param env_config: further environment keys (not those of the agents or noises).
    :param trust_models: load a model path the SB3 way, unpickling what it holds.
    :raises ValueError: for a bad argument, naming it and what is allowed.
    """

    def __init__(
        self,
        agent: str,
        opponent: PolicyLike | None = None,
        *,
        opponent_label: str | None = None,
        ped_noise: float = 0.0,
        av_noise: float = PAPER_AV_NOISE,
        episodes: int = 5,
        seed: int = 0,
        countdown: float = DEFAULT_COUNTDOWN,
        pause: float = DEFAULT_PAUSE,
        size: tuple[int, int] = DEFAULT_SIZE,
        env_config: Mapping[str, Any] | None = None,
        trust_models: bool = False,
    ) -> None:
        self.agent = check_agent("agent", agent)
        self.opponent_agent = next(a for a in AGENTS if a != self.agent)
        self.episodes = check_positive_int("episodes", episodes)
        self.seed = check_seed("seed", seed)
        width, height = (check_positive_int("size", side) for side in size)
        config = {
            **dict(env_config or {}),
            "controlled": "both",
            "av_noise": check_noise("av_noise", av_noise),
            "pedestrian_noise": check_noise("ped_noise", ped_noise),
            "screen_width": width,
            "screen_height": height,
        }
        self.env = CrosswalkEnv(config=config, render_mode="rgb_array")
        try:
            self.policy, label = self._resolve(opponent, trust_models)
        except BaseException:
            self.env.close()
            raise
        self.opponent_label = opponent_label or label
        self.fps = int(self.env.config["policy_frequency"])
        self._countdown = round(check_noise("countdown", countdown) * self.fps)
        self._pause = round(check_noise("pause", pause) * self.fps)
        self.outcomes: list[EpisodeOutcome] = []
        self.episode = 0
        self.phase = "ready"
        self.quit = False
        self._ticks_left = 0
        self._scene: pygame.Surface | None = None
        self._fonts: tuple[pygame.font.Font, pygame.font.Font] | None = None
        self._start_episode()

    def _resolve(self, opponent: PolicyLike | None, trust: bool) -> tuple[Policy, str]:
        agent = self.opponent_agent
        if opponent is None or opponent == "rules":
            rule = get_setting("X").rule(agent)
            assert rule is not None
            return make_rule(agent, rule, self.env.config), f"the rule {rule}"
        if isinstance(opponent, (str, os.PathLike)):
            return load_policy(opponent, agent, trust=trust), os.fspath(opponent)
        if callable(getattr(opponent, "predict", None)):
            check_policy_space(agent, opponent)
            return opponent, type(opponent).__name__
        raise ValueError(
            f"opponent must be None, 'rules', a model path or an object with predict(); "
            f"got {type(opponent).__name__}."
        )

    # ----------------------------------------------------------------- state

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the window: the scene and the strip below it [px]."""
        config = self.env.config
        return config["screen_width"], config["screen_height"] + self._strip_height()

    def result(self) -> PlayResult:
        """The session so far."""
        return PlayResult(self.agent, self.opponent_label, tuple(self.outcomes), self.quit)

    def _start_episode(self) -> None:
        self.env.reset(seed=episode_seed(self.seed, self.episode))
        self.phase, self._ticks_left = "ready", self._countdown
        self._render()

    def _render(self) -> None:
        frame = self.env.render()
        assert frame is not None  # render_mode="rgb_array"
        self._scene = pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))

    def tick(self, controls: Controls) -> bool:
        """Advance one tick with the player's ``controls``; False once the session is over
        (the last episode's outcome shown, or the player quit)."""
        if self.phase == "done":
            return False
        if controls.quit:
            self.quit = len(self.outcomes) < self.episodes
            self.phase = "done"
            return False
        if controls.restart and self.phase in ("ready", "running"):
            self._start_episode()
            return True
        if self.phase == "ready":
            if self._ticks_left > 0:
                self._ticks_left -= 1
                return True
            self.phase = "running"
        if self.phase == "running":
            self._step(controls.held)
            return True
        if self._ticks_left > 0:  # the outcome pause
            self._ticks_left -= 1
            return True
        if len(self.outcomes) >= self.episodes:
            self.phase = "done"
            return False
        self.episode += 1
        self._start_episode()
        return True

    def _step(self, held: Collection[int]) -> None:
        env = self.env
        mine = human_action(self.agent, held)
        action, _ = self.policy.predict(
            env.observe_agent(self.opponent_agent)[None, :], deterministic=True
        )
        theirs = int(check_policy_actions(self.opponent_agent, self.policy, action, 1)[0])
        _, _, terminated, truncated, _ = env.step(
            (mine, theirs) if self.agent == "av" else (theirs, mine)
        )
        self._render()
        if terminated or truncated:
            self.outcomes.append(
                EpisodeOutcome(
                    seed=episode_seed(self.seed, self.episode),
                    steps=int(env.steps),
                    frames=int(env.steps) + 1,
                    collision=bool(env.collision),
                    timeout=bool(truncated and not env.collision),
                    av_time_to_goal=env.av_time_to_goal,
                    pedestrian_time_to_goal=env.pedestrian_time_to_goal,
                )
            )
            self.phase, self._ticks_left = "over", self._pause

    # ----------------------------------------------------------------- drawing

    def _ensure_fonts(self) -> tuple[pygame.font.Font, pygame.font.Font]:
        if self._fonts is None or not pygame.font.get_init():
            pygame.font.init()
            banner = pygame.font.Font(None, _BANNER_FONT_SIZE)
            banner.set_bold(True)
            self._fonts = (pygame.font.Font(None, _STRIP_FONT_SIZE), banner)
        return self._fonts

    def _strip_height(self) -> int:
        return 2 * self._ensure_fonts()[0].get_linesize() + 2 * _PADDING

    def status_lines(self) -> tuple[str, str]:
        """The strip's two lines: the key map, then the episode and the tally."""
        shown = min(self.episode + 1, self.episodes)
        return (
            KEY_HELP[self.agent],
            f"you: the {self.agent}   opponent: {self.opponent_label}   "
            f"episode {shown} of {self.episodes}   tally: {self.result().tally()}",
        )

    def banner(self) -> tuple[str, tuple[int, int, int]] | None:
        """The text over the scene and its box colour: the countdown, or the last outcome."""
        if self.phase == "ready" and self._ticks_left > 0:
            return f"ready... {math.ceil(self._ticks_left / self.fps)}", (40, 40, 48)
        if self.phase in ("over", "done") and self.outcomes:
            label = self.outcomes[-1].label
            return label.upper(), _OUTCOME_COLORS[label]
        return None

    def draw(self, surface: pygame.Surface) -> None:
        """Paint the scene, the banner and the strip onto ``surface`` (of :attr:`size`)."""
        strip_font, banner_font = self._ensure_fonts()
        assert self._scene is not None
        surface.blit(self._scene, (0, 0))
        scene_width, scene_height = self._scene.get_size()
        banner = self.banner()
        if banner is not None:
            text = banner_font.render(banner[0], True, _TEXT_COLOR)
            box = text.get_rect().inflate(24, 12)
            box.center = (scene_width // 2, scene_height // 2)
            pygame.draw.rect(surface, banner[1], box)
            pygame.draw.rect(surface, _TEXT_COLOR, box, 1)
            surface.blit(text, text.get_rect(center=box.center))
        strip = pygame.Rect(0, scene_height, surface.get_width(), self._strip_height())
        pygame.draw.rect(surface, _STRIP_COLOR, strip)
        y = scene_height + _PADDING
        for line in self.status_lines():
            surface.blit(strip_font.render(line, True, _TEXT_COLOR), (_PADDING + 2, y))
            y += strip_font.get_linesize()

    def close(self) -> None:
        """Close the environment."""
        self.env.close()


#: SDL's video drivers that show no window.
_WINDOWLESS_DRIVERS = ("offscreen", "dummy")


def _open_display() -> None:
    """Start pygame's display, refusing one that shows nothing unless SDL_VIDEODRIVER asked
    for it: without a screen, SDL on Linux falls back to its offscreen driver, and a game
    would run unseen."""
    asked = os.environ.get("SDL_VIDEODRIVER", "")
    no_screen = sys.platform.startswith("linux") and not any(
        os.environ.get(key) for key in ("DISPLAY", "WAYLAND_DISPLAY")
    )
    if no_screen and not asked:  # refuse before SDL probes and prints its own complaints
        raise RuntimeError(
            "no display to open a window on (DISPLAY and WAYLAND_DISPLAY are unset); "
            "play needs a screen"
        )
    try:
        pygame.display.init()
    except pygame.error as error:
        raise RuntimeError(f"cannot open a window to play in: {error}") from error
    if pygame.display.get_driver() in _WINDOWLESS_DRIVERS and asked not in _WINDOWLESS_DRIVERS:
        pygame.display.quit()
        raise RuntimeError("no display to open a window on; play needs a screen")


def play(
    agent: str,
    opponent: PolicyLike | None = None,
    *,
    controls: ControlSource | Iterable[Controls | Collection[int]] | None = None,
    realtime: bool = True,
    **session: Any,
) -> PlayResult:
    """Play ``agent`` against ``opponent`` in a pygame window until the last episode's
    outcome has been shown or the player quits; returns how it went.

    :param agent: the player's agent: 'pedestrian' or 'av'.
    :param opponent: the other agent's policy (see :class:`PlaySession`).
    :param controls: the input, read once per tick: None for the keyboard
        (:class:`KeyboardControls`), a :data:`ControlSource`, or a script of
        :class:`Controls` / held keys per tick (:func:`scripted_controls`).
    :param realtime: wait so that a tick lasts 1 / policy_frequency seconds (default True;
        False runs as fast as it can, for tests).
    :param session: :class:`PlaySession`'s keyword arguments (noises, episodes, seed, ...).
    :raises RuntimeError: when no window can be opened (no display; SDL_VIDEODRIVER=offscreen
        runs the game unseen, as the tests do).
    """
    if controls is None:
        source: ControlSource = KeyboardControls()
    elif callable(controls):
        source = controls
    else:
        source = scripted_controls(controls)
    game: PlaySession | None = None
    try:
        _open_display()
        game = PlaySession(agent, opponent, **session)
        try:
            screen = pygame.display.set_mode(game.size)
        except pygame.error as error:
            raise RuntimeError(f"cannot open a window to play in: {error}") from error
        pygame.display.set_caption(f"highway-crosswalk: you are the {game.agent}")
        clock = pygame.time.Clock()
        while True:
            game.draw(screen)
            pygame.display.flip()
            if realtime:
                clock.tick(game.fps)
            if not game.tick(source()):
                break
        return game.result()
    finally:
        if game is not None:
            game.close()
        pygame.display.quit()


__all__ = [
    "AV_KEYS",
    "Controls",
    "ControlSource",
    "KEY_HELP",
    "KeyboardControls",
    "QUIT_KEY",
    "RESTART_KEY",
    "WALK_KEY",
    "PlayResult",
    "PlaySession",
    "human_action",
    "play",
    "scripted_controls",
]
