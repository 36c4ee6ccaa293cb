"""The avoidability test of a pedestrian's step-out, on constructed situations, and its
bookkeeping in evaluations (the last walk start of each episode, both engines)."""

from __future__ import annotations

import numpy as np
import pytest

from highway_crosswalk.envs.observations import Obs
from highway_crosswalk.envs.rules import AVBestResponse, WalkAtOncePedestrian
from highway_crosswalk.evaluation.avoidability import (
    MAX_DECELERATION,
    REACTION_TIME,
    avoidable,
    braking_distance,
    stopping_distance,
)
from highway_crosswalk.evaluation.evaluator import evaluate

KMH_50 = 50 / 3.6  # [m/s]
ETA = 0.5  # [m] evaluation margin


def state(
    gap: float, speed: float = KMH_50, lateral: float = 1.6, side: str = "right"
) -> np.ndarray:
    """The true state of a pedestrian stepping out ``gap`` metres in front of the AV's front,
    ``lateral`` metres beside its centre line, on its way towards it."""
    s = np.zeros(len(Obs))
    s[Obs.DX] = gap + 2.5  # dx is measured from the AV's centre; its front is 2.5 m ahead
    s[Obs.AV_SPEED] = speed
    s[Obs.WALKING_SPEED] = 1.4
    s[Obs.SIDE] = 1.0 if side == "right" else 0.0
    # from the right sidewalk a pedestrian walks towards -y: it is at +lateral, and vice versa
    s[Obs.DY] = lateral if side == "right" else -lateral
    return s


def test_stepping_out_5_m_before_a_car_at_50_kmh_is_unavoidable() -> None:
    assert not avoidable(state(5.0), ETA)[0]
    assert not avoidable(state(5.0, side="left"), ETA)[0]


def test_stepping_out_60_m_before_a_car_at_50_kmh_is_avoidable() -> None:
    assert avoidable(state(60.0), ETA)[0]


def test_the_braking_distance_is_the_environments_own() -> None:
    from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv

    for kmh in (50.0, 32.4, 1.8):
        env = CrosswalkEnv(config={"initial_speed_range": (kmh, kmh)})
        env.reset(seed=0)
        start = env.av.position[0]
        while env.av.speed > 0.0:
            env.step(0)  # brake hard
        assert env.av.position[0] - start == pytest.approx(braking_distance(kmh / 3.6), abs=1e-9)
    # about the continuous v^2 / (2 a) plus half a step at the speed
    assert braking_distance(KMH_50) == pytest.approx(
        KMH_50**2 / (2 * MAX_DECELERATION) + KMH_50 * 0.05, abs=0.06
    )


def test_the_stopping_boundary_is_reaction_step_and_hardest_braking() -> None:
    needed = stopping_distance(KMH_50)
    assert needed == pytest.approx(KMH_50 * REACTION_TIME + braking_distance(KMH_50))
    # the grown front must halt before the line: gap - eta >= the stopping distance
    assert avoidable(state(needed + ETA + 1e-6), ETA)[0]
    assert not avoidable(state(needed + ETA - 0.05), ETA)[0]


def test_a_car_that_clears_the_crossing_before_the_pedestrian_reaches_its_lane() -> None:
    # 1 m before the front, far from the lane: the car is past long before the pedestrian
    assert avoidable(state(1.0, lateral=6.0), ETA)[0]
    # the same step-out at the lane's edge is unavoidable
    assert not avoidable(state(1.0, lateral=1.6), ETA)[0]


def test_a_car_at_standstill_on_the_crossing_is_walked_into_unavoidably() -> None:
    # its front already past the line (gap < 0), speed 0: it can neither stop before nor clear
    assert not avoidable(state(-1.0, speed=0.0), ETA)[0]
    # a car standing before the line can always stop
    assert avoidable(state(3.0, speed=0.0), ETA)[0]


def test_a_pedestrian_walking_away_from_the_lane_counts_as_avoidable() -> None:
    away = state(1.0, lateral=-2.5)  # from the right, already beyond the AV's lane
    assert avoidable(away, ETA)[0]


def test_no_walk_start_is_not_avoidable_and_batches_are_judged_row_by_row() -> None:
    rows = np.stack([state(5.0), state(60.0), np.full(len(Obs), np.nan)])
    assert avoidable(rows, ETA).tolist() == [False, True, False]


@pytest.mark.parametrize("engine", ["reference", "vector"])
def test_evaluations_split_collisions_by_the_last_walk_start(engine: str) -> None:
    result = evaluate(
        "2", 0.0, episodes=300, seed=3, av_model=AVBestResponse(),
        ped_model=WalkAtOncePedestrian(), progress=False, engine=engine,
    )  # fmt: skip
    assert result.walk_state is not None
    # the walk-at-once pedestrian starts at the first step: the AV 1 to 5 s before the line
    ttc = result.walk_state[:, Obs.TTC]
    assert np.all((ttc >= 1.0 - 1e-9) & (ttc <= 5.0 + 1e-9))
    judged = avoidable(result.walk_state, result.collision_margin)
    assert result.avoidable_collisions == int((result.collided & judged).sum())
    assert result.collisions > 0  # the best response does not yield to it in time
    assert result.avoidable_collisions + result.unavoidable_collisions == result.collisions
    data = result.to_dict()
    assert data["avoidable_collisions"] == result.avoidable_collisions
    assert data["av_timeouts"] == result.av_timeouts
