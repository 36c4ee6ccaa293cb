"""A street beyond the paper's pair, as one episode runs it: who is there, who sees whom, what
each observes, and what the pedestrians that no one controls decide.

The environment keeps its AV and its first pedestrian (``env.pedestrian``, the one a
controlled pedestrian is); a :class:`StreetScene` adds the others and the parked cars of the
episode's :class:`~highway_crosswalk.envs.street.StreetLayout`. The paper's street has no
scene (``env.scene is None``) and runs as it always did.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from highway_crosswalk.envs.actions import PedestrianAction, check_policy_actions
from highway_crosswalk.envs.observations import (
    OCCLUDER_RANGE,
    SlotObservation,
    add_noise_inplace,
    pedestrian_views,
)
from highway_crosswalk.envs.occlusion import driver_eye, occluders, sight_clear
from highway_crosswalk.envs.road_users import Pedestrian
from highway_crosswalk.envs.rules import RulePolicy, make_rule
from highway_crosswalk.envs.street import ParkedCar, StreetLayout

if TYPE_CHECKING:
    from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv

_WAIT, _WALK = int(PedestrianAction.WAIT), int(PedestrianAction.WALK)


class StreetScene:
    """The pedestrians and parked cars of one episode, and their sight lines.

    :param env: the environment (its road, street, AV, first pedestrian and config).
    :param layout: the episode's layout (its first pedestrian is ``env.pedestrian``).
    :param slots: the AV's slot observation.
    """

    def __init__(self, env: CrosswalkEnv, layout: StreetLayout, slots: SlotObservation) -> None:
        config, street = env.config, env.street
        self.env = env
        self.slots = slots
        self.pedestrians: list[Pedestrian] = [env.pedestrian]
        for start in layout.pedestrians[1:]:
            self.pedestrians.append(
                Pedestrian(
                    env.road,
                    [start.x, street.pedestrian_start_y(start.side)],
                    walking_speed=start.walking_speed,
                    direction=1 if start.side == "left" else -1,
                    goal_y=street.pedestrian_goal_y(start.side),
                    collision_margin=config["collision_margin"],
                    stops=config["pedestrian_stops"],
                    carriageway=(0.0, street.width),
                )
            )
        for ped, start in zip(self.pedestrians, layout.pedestrians, strict=True):
            ped.appears_at = start.appears_at
        self.leaders = np.array([start.leader for start in layout.pedestrians])
        """Index of each pedestrian's group leader (itself for a leader)."""
        self.parked_cars = [ParkedCar(env.road, box) for box in layout.parked]
        self._far_ends = np.array([box[2] for box in layout.parked])
        self.blockers = occluders(layout.parked if config["occlusion"] else [])
        count = len(self.pedestrians)
        self.visible = np.zeros(count, dtype=bool)
        """Whether the AV's driver and each pedestrian see each other now."""
        self.last_seen = np.zeros((count, 6))
        """Each pedestrian's state [x, y, speed, v_walk, PDTC, side] when last seen."""
        self.seen_at = np.full(count, -np.inf)
        """When each pedestrian was last seen [s] (-inf: never)."""
        self.views = np.zeros((count, 10), dtype=np.float32)
        """Each pedestrian's (noisy, scaled) observation of the AV and itself."""
        self.hit = -1
        """The pedestrian the AV hit (-1: none)."""
        self.walk_states = np.full((count, 10), np.nan)
        """Each pedestrian's true paper state (:class:`~highway_crosswalk.envs.observations.
        Obs`) at its last wait -> walk, or, where the AV could not see it then, on the first
        step after it came into sight still walking: the moment the avoidability test judges,
        the first the AV could know (NaN: never)."""
        self._unseen_start = np.zeros(count, dtype=bool)
        self._policy = _others_policy(config)

    # ----------------------------------------------------------------- who is there

    def present(self) -> np.ndarray:
        """Which pedestrians have stepped up to their curb (their start delay is over)."""
        time = self.env.time
        return np.array([time >= ped.appears_at for ped in self.pedestrians])

    def states(self) -> np.ndarray:
        """Each pedestrian's true [x, y, speed, v_walk, PDTC, side] (P, 6)."""
        return np.array(
            [
                (
                    p.position[0],
                    p.position[1],
                    p.speed,
                    p.walking_speed,
                    p.remaining_distance,
                    0.0 if p.crossing_direction > 0 else 1.0,
                )
                for p in self.pedestrians
            ]
        )

    def av_state(self) -> np.ndarray:
        """The AV's [x, y, speed, |acceleration|, street width, occluder ahead]: the distance
        from its front to the far end of the nearest parked car ending ahead of it (where a
        hidden pedestrian may step out), :data:`OCCLUDER_RANGE` with none."""
        av = self.env.av
        front = av.position[0] + av.LENGTH / 2
        ahead = self._far_ends[self._far_ends > front] - front
        occluder = min(float(ahead.min()), OCCLUDER_RANGE) if ahead.size else OCCLUDER_RANGE
        return np.array(
            [
                av.position[0],
                av.position[1],
                av.speed,
                abs(av.acceleration),
                self.env.street.width,
                occluder,
            ]
        )

    # ----------------------------------------------------------------- sight and observations

    def observe(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The sight lines of now, then the AV's slot observation and every pedestrian's
        view (noisy, scaled, float32). Draws the AV's normals, then the pedestrians'."""
        env, config = self.env, self.env.config
        av_state, states = self.av_state(), self.states()
        present = self.present()
        eyes = np.broadcast_to(driver_eye(env.av.position), states[:, :2].shape)
        self.visible = present & sight_clear(eyes, states[:, :2], self.blockers)
        self.last_seen[self.visible] = states[self.visible]
        self.seen_at[self.visible] = env.time
        walking = np.array([p.walking for p in self.pedestrians])
        sighted = self._unseen_start & self.visible & walking
        if sighted.any():  # a hidden start comes into sight: what the AV can know from now
            truth = pedestrian_views(av_state, states, np.ones_like(sighted), config["ttc_max"])
            self.walk_states[sighted] = truth[sighted]
            self._unseen_start &= ~sighted
        if self.slots.unseen == "last_seen":
            known = np.where(self.visible[:, None], states, self.last_seen)
            shown = present & np.isfinite(self.seen_at)
        else:
            known, shown = states, self.visible
        age = np.where(shown, env.time - self.seen_at, 0.0)
        ttc_max = config["ttc_max"]
        av_obs = self.slots.state(av_state, known, shown, age, ttc_max)
        noise = rng.standard_normal(av_obs.size)
        av_obs *= np.where(self.slots.noisy, 1.0 + noise * config["av_noise"], 1.0)
        views = pedestrian_views(av_state, states, self.visible, ttc_max)
        add_noise_inplace(views, np.asarray([[config["pedestrian_noise"]]]), rng)
        if config["normalize_observation"]:
            av_obs /= self.slots.scale
            views /= np.asarray(config["observation_scale"])
        self.views = views.astype(np.float32)
        return av_obs.astype(np.float32), self.views[0]

    # ----------------------------------------------------------------- decisions and events

    def act(self, first_action: int | None) -> list[int | None]:
        """Set every pedestrian's walking: the first's from ``first_action`` (None: it has
        arrived), the others' from their decisions, and return them all (None: arrived). A
        follower takes its leader's action; a leader its policy's, on its own view; one not
        yet at its curb waits. Each start (wait -> walk) records its state."""
        present = self.present()
        was_walking = [ped.walking for ped in self.pedestrians]
        if first_action is not None:
            self.pedestrians[0].set_walking(first_action == _WALK)
        actions: list[int | None] = [first_action]
        others = [i for i in range(1, len(self.pedestrians)) if self.leaders[i] == i]
        decided = {}
        if others:
            views = self.views[others]
            if isinstance(self._policy, RulePolicy):
                chosen = self._policy.predict(views)[0]
            else:
                chosen, _ = self._policy.predict(views, deterministic=True)
            chosen = check_policy_actions("pedestrian", self._policy, chosen, len(others))
            decided = dict(zip(others, chosen.tolist(), strict=True))
        for i, ped in enumerate(self.pedestrians[1:], start=1):
            lead = int(self.leaders[i])
            action = actions[lead] if lead != i else decided[i]
            if action is None or ped.arrived:
                actions.append(None)
                continue
            action = action if present[i] else _WAIT
            ped.set_walking(action == _WALK)
            actions.append(action)
        starts = [i for i, p in enumerate(self.pedestrians) if p.walking and not was_walking[i]]
        if starts:
            sees = np.ones(len(self.pedestrians), dtype=bool)
            ttc_max = self.env.config["ttc_max"]
            views = pedestrian_views(self.av_state(), self.states(), sees, ttc_max)
            self.walk_states[starts] = views[starts]
            self._unseen_start[starts] = ~self.visible[starts]
        return actions

    def info(self) -> dict[str, Any]:
        """The street's entries of the step's info (each of one type from step to step)."""
        return {
            "pedestrians_arrived": np.array([p.arrived for p in self.pedestrians]),
            "pedestrians_visible": self.visible.copy(),
            "hit_pedestrian": int(self.hit),
        }


def _others_policy(config: Mapping[str, Any]) -> Any:
    """The policy of the pedestrians no one controls: ``pedestrian_policy`` (a rule by name,
    or a model)."""
    policy = config["pedestrian_policy"]
    return make_rule("pedestrian", policy, config) if isinstance(policy, str) else policy
