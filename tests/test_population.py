"""The pedestrian populations: the scripted pedestrians' behaviour, the versioned lists, and
what the AV and pedestrian specs resolve to."""

from __future__ import annotations

import math

import numpy as np
import pytest

from highway_crosswalk.envs.actions import PedestrianAction
from highway_crosswalk.envs.observations import Obs
from highway_crosswalk.envs.rules import (
    HesitantPedestrian,
    PedestrianTTCRule,
    RandomStartPedestrian,
    StochasticPedestrian,
    WalkAtOncePedestrian,
)
from highway_crosswalk.evaluation.population import (
    POPULATIONS,
    TRAINING_POPULATIONS,
    population,
    resolve_avs,
    resolve_pedestrians,
)
from highway_crosswalk.training.options import OPPONENT_POPULATIONS

WAITING = np.zeros((20_000, len(Obs)))
WALKING = np.zeros((20_000, len(Obs)))
WALKING[:, Obs.PEDESTRIAN_SPEED] = 0.7  # scaled: 1.4 m/s


def test_walk_at_once_always_walks() -> None:
    actions, _ = WalkAtOncePedestrian().predict(WAITING[:5])
    assert actions.tolist() == [PedestrianAction.WALK] * 5
    assert WalkAtOncePedestrian().act_one(WAITING[0]) == PedestrianAction.WALK


def test_random_start_waits_exponentially_then_never_stops() -> None:
    policy = RandomStartPedestrian(mean_wait=2.0, seed=0)
    starts = policy.predict(WAITING)[0].mean()
    assert starts == pytest.approx(1 - math.exp(-0.1 / 2.0), rel=0.1)
    assert np.all(policy.predict(WALKING)[0] == PedestrianAction.WALK)


def test_hesitant_starts_and_stops_at_its_rates() -> None:
    policy = HesitantPedestrian(seed=1)
    assert policy.predict(WAITING)[0].mean() == pytest.approx(policy.start_probability, rel=0.1)
    stops = 1 - policy.predict(WALKING)[0].mean()
    assert stops == pytest.approx(1 - math.exp(-0.1 / 1.5), rel=0.1)


def test_stochastic_pedestrians_repeat_from_a_seed_and_take_given_draws() -> None:
    a, b = HesitantPedestrian(seed=5), HesitantPedestrian(seed=5)
    assert np.array_equal(a.predict(WAITING[:100])[0], b.predict(WAITING[:100])[0])
    a.reseed(7)
    b.reseed(7)
    assert np.array_equal(a.predict(WAITING[:100])[0], b.predict(WAITING[:100])[0])
    draws = np.array([0.0, 0.999])
    assert a.act_with(WAITING[:2] * a.scale, draws).tolist() == [1, 0]
    assert a.act_with(WALKING[:2] * a.scale, draws).tolist() == [0, 1]


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_stochastic_pedestrians_refuse_a_non_positive_time(bad: float) -> None:
    with pytest.raises(ValueError, match="mean_wait must be > 0"):
        StochasticPedestrian(mean_wait=bad)


def test_population_v1_is_the_documented_list() -> None:
    names = [m.name for m in POPULATIONS["v1"]]
    assert names == [
        "ttc-3s", "ttc-2s", "ttc-1.5s", "walk-at-once", "random-start", "hesitant",
        "learned-s2-a0.0", "learned-s2-a0.1", "learned-s2-a0.5",
    ]  # fmt: skip
    assert set(TRAINING_POPULATIONS) == set(OPPONENT_POPULATIONS)
    trained = {m.name for m in TRAINING_POPULATIONS["train-v1"]}
    learned_v1 = {n for n in names if n.startswith("learned")}
    assert not trained & learned_v1  # the evaluated learned pedestrians stay unseen
    with pytest.raises(ValueError, match="Unknown population 'v9'.*allowed"):
        population("v9")


def test_resolving_pedestrians_and_avs() -> None:
    peds = dict(resolve_pedestrians(["ttc-2s", "hesitant", "setting-2_ped-0.3"], seed=3))
    assert isinstance(peds["ttc-2s"], PedestrianTTCRule) and peds["ttc-2s"].ttc_threshold == 2.0
    assert isinstance(peds["hesitant"], HesitantPedestrian)
    assert peds["setting-2_ped-0.3"].action_space.n == 2
    assert len(resolve_pedestrians(["v1"])) == len(POPULATIONS["v1"])
    avs = [name for name, _ in resolve_avs(["shipped"])]
    assert avs[0] == "rules" and "setting-1_ped-0.1" in avs
    with pytest.raises(ValueError, match="Unknown pedestrian 'nobody'"):
        resolve_pedestrians(["nobody"])
    with pytest.raises(ValueError, match="unique; given twice"):
        resolve_avs(["rules", "rules"])


def test_a_directory_of_runs_gives_each_run_its_model(tmp_path) -> None:
    from highway_crosswalk.agents.pretrained import pretrained_path

    for name in ("a", "b"):
        (tmp_path / "runs" / name).mkdir(parents=True)
        source = pretrained_path("setting-2_ped-0.1") / "pedestrian.zip"
        (tmp_path / "runs" / name / "pedestrian.zip").write_bytes(source.read_bytes())
    resolved = resolve_pedestrians([tmp_path])
    assert [name for name, _ in resolved] == ["runs/a", "runs/b"]
    with pytest.raises(ValueError, match="No av.zip"):
        resolve_avs([tmp_path])
