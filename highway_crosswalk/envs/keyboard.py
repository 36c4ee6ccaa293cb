"""The keyboard as a controller: which keys give which action, and the keys held.

Shared by highway-env's ``manual_control`` key of the environment (a window,
``render_mode="human"``) and by ``highway-crosswalk play``
(:mod:`highway_crosswalk.evaluation.play`).

| who | key | action |
| --- | --- | --- |
| pedestrian | SPACE held / released | walk / wait |
| AV | UP, RIGHT, no key, DOWN, LEFT, SPACE | +3, +1, 0, -3.8, -5.8, -9.8 m/s^2 |
| AV | 1, 2, 3, 4, 5, 6 (also on the keypad) | -9.8, -5.8, -3.8, 0, +1, +3 m/s^2 |

With several AV keys held the lowest acceleration wins.
"""

from __future__ import annotations

from collections.abc import Collection

import pygame

from highway_crosswalk.envs.actions import AVAction, PedestrianAction, check_agent

#: The AV's keys and the action each one holds.
AV_KEYS: dict[int, AVAction] = {
    pygame.K_UP: AVAction.ACCELERATE,
    pygame.K_RIGHT: AVAction.ACCELERATE_SOFT,
    pygame.K_DOWN: AVAction.BRAKE_SOFT,
    pygame.K_LEFT: AVAction.BRAKE,
    pygame.K_SPACE: AVAction.BRAKE_HARD,
    **{getattr(pygame, f"K_{i + 1}"): action for i, action in enumerate(AVAction)},
    **{getattr(pygame, f"K_KP{i + 1}"): action for i, action in enumerate(AVAction)},
}
#: The pedestrian's key: walk while it is held, wait otherwise.
WALK_KEY = pygame.K_SPACE


def human_action(agent: str, held: Collection[int]) -> int:
    """The action of ``agent`` ('av' or 'pedestrian') while the keys ``held`` are down."""
    if check_agent("agent", agent) == "pedestrian":
        return int(PedestrianAction.WALK if WALK_KEY in held else PedestrianAction.WAIT)
    chosen = [AV_KEYS[key] for key in held if key in AV_KEYS]
    if not chosen:
        return int(AVAction.COAST)
    return int(min(chosen, key=lambda action: action.acceleration))


class HeldKeys:
    """The keys down, kept from pygame's KEYDOWN / KEYUP events (:meth:`handle`); a key
    pressed and released between two reads still counts as held at the next one
    (:meth:`read`), so that a short tap is never lost."""

    def __init__(self) -> None:
        self._held: set[int] = set()
        self._pressed: set[int] = set()

    def handle(self, event: pygame.event.Event) -> None:
        """Take one event into account (any other than a key event is ignored)."""
        if event.type == pygame.KEYDOWN:
            self._held.add(event.key)
            self._pressed.add(event.key)
        elif event.type == pygame.KEYUP:
            self._held.discard(event.key)
        elif event.type == pygame.WINDOWFOCUSLOST:  # its KEYUPs go to another window
            self._held.clear()

    def read(self) -> frozenset[int]:
        """The keys held now or pressed since the last read."""
        keys = frozenset(self._held | self._pressed)
        self._pressed.clear()
        return keys


__all__ = ["AV_KEYS", "WALK_KEY", "HeldKeys", "human_action"]
