"""The level-1 rules: the TTC-rule pedestrian and the best-response AV."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from highway_crosswalk import AVAction, AVBestResponse, Obs, PedestrianAction, PedestrianTTCRule
from highway_crosswalk.envs.actions import AV_ACCELERATIONS
from highway_crosswalk.envs.config import AV_RULES, DEFAULT_OBSERVATION_SCALE, PEDESTRIAN_RULES
from highway_crosswalk.envs.rules import AV_RULE_CLASSES, PEDESTRIAN_RULE_CLASSES

SCALE = np.array(DEFAULT_OBSERVATION_SCALE)


def physical_obs(**components):
    """A scaled observation from physical component values (defaults: a waiting pedestrian)."""
    s = np.zeros(10)
    s[Obs.WALKING_SPEED] = 1.38
    s[Obs.AV_SPEED] = 12.0
    s[Obs.PDTC] = 7.0
    s[Obs.STREET_WIDTH] = 6.0
    for name, value in components.items():
        s[Obs[name]] = value
    return s / SCALE


def test_rule_names_match_config():
    assert tuple(AV_RULE_CLASSES) == AV_RULES
    assert tuple(PEDESTRIAN_RULE_CLASSES) == PEDESTRIAN_RULES


@pytest.mark.parametrize(
    ("ttc", "dx", "speed", "expected"),
    [
        (2.99, 20.0, 0.0, PedestrianAction.WAIT),
        (3.0, 20.0, 0.0, PedestrianAction.WALK),
        (7.0, 20.0, 0.0, PedestrianAction.WALK),
        (-0.5, -3.9, 0.0, PedestrianAction.WAIT),
        (-0.5, -4.0, 0.0, PedestrianAction.WALK),
        (0.5, 5.0, 1.38, PedestrianAction.WALK),  # once walking, keeps walking
    ],
)
def test_pedestrian_rule(ttc, dx, speed, expected):
    action, state = PedestrianTTCRule().predict(
        physical_obs(TTC=ttc, DX=dx, PEDESTRIAN_SPEED=speed)
    )
    assert action == expected and state is None


@pytest.mark.parametrize(
    "rule", [PedestrianTTCRule(), AVBestResponse(), PedestrianTTCRule(normalized=False)]
)
def test_act_one_equals_predict(rule):
    """The environment's one-observation path gives predict's action, also at the thresholds
    (observations as the env makes them: float32, scaled)."""
    rng = np.random.default_rng(0)
    edges = [
        physical_obs(TTC=3.0, DX=20.0),
        physical_obs(TTC=2.0, DX=-4.0),
        physical_obs(TTC=2.0, DX=-3.99),
        physical_obs(TTC=1.0, DX=5.0, PEDESTRIAN_SPEED=1e-9),
    ]
    noisy = [
        physical_obs(TTC=t, DX=d, PEDESTRIAN_SPEED=v) * (1 + 0.3 * rng.standard_normal(10))
        for t, d, v in zip(
            rng.uniform(-1, 8, 500),
            rng.uniform(-8, 40, 500),
            rng.choice([0.0, 1.4], 500),
            strict=True,
        )
    ]
    observations = np.asarray(edges + noisy, dtype=np.float32)
    batch, _ = rule.predict(observations)
    assert [rule.act_one(obs) for obs in observations] == batch.tolist()
    assert len(set(batch.tolist())) > 1  # both actions (the AV: several) occur


def test_rule_predict_batches_and_rejects_bad_shapes():
    batch = np.stack([physical_obs(TTC=1.0, DX=20.0), physical_obs(TTC=4.0, DX=20.0)])
    actions, _ = PedestrianTTCRule().predict(batch)
    assert actions.tolist() == [0, 1]
    with pytest.raises(ValueError, match="shape"):
        PedestrianTTCRule().predict(np.zeros(9))


def test_best_response_holds_limit_while_pedestrian_waits():
    rule = AVBestResponse()
    limit = 50 / 3.6
    for v in (8.0, limit - 0.05, limit, limit + 0.2):
        action, _ = rule.predict(physical_obs(AV_SPEED=v, DX=30.0))
        expected = np.argmin(np.abs(v + AV_ACCELERATIONS * 0.1 - limit))
        assert action == expected
    assert rule.predict(physical_obs(AV_SPEED=8.0, DX=30.0))[0] == AVAction.ACCELERATE


def test_best_response_slows_toward_d_low_over_crossing_time():
    rule = AVBestResponse()
    obs = physical_obs(AV_SPEED=13.0, DX=22.5, PEDESTRIAN_SPEED=1.5, WALKING_SPEED=1.5, PDTC=6.0)
    # d_low = 22.5 - 2.5 = 20 m, dt_ped = 6 / 1.5 = 4 s: v_best = 5 m/s.
    phys = np.atleast_2d(obs) * SCALE
    assert rule.best_speed(phys)[0] == pytest.approx(5.0)
    action, _ = rule.predict(obs)
    assert action == AVAction.BRAKE_HARD  # 13 - 0.98 is the closest to 5 m/s
    # Once the pedestrian is behind the AV's front, back to the limit.
    assert rule.best_speed(np.atleast_2d(physical_obs(DX=2.0, PEDESTRIAN_SPEED=1.5)) * SCALE)[
        0
    ] == pytest.approx(50 / 3.6)


@pytest.mark.parametrize("ttc_init", [2.0, 3.5])
def test_rules_in_the_env(make_env, ttc_init):
    """TTC_init 2 s: the pedestrian waits (the AV holds the limit) until the AV is 4 m past.
    TTC_init 3.5 s: it walks at once, and the best response slows down."""
    env = make_env(
        "crosswalk-multi-agent-v0",
        av_noise=0.0,
        initial_ttc_range=(ttc_init, ttc_init),
        initial_speed_range=(50.0, 50.0),
    )
    (obs_av, obs_ped), _ = env.reset(seed=0)
    av_rule, ped_rule = AVBestResponse(), PedestrianTTCRule()
    speeds_waiting, slowed, started_at = [], False, None
    for _ in range(150):
        av_action, _ = av_rule.predict(obs_av)
        ped_action, _ = ped_rule.predict(obs_ped)
        state = env.true_state()
        was_walking = env.pedestrian.walking
        if not was_walking and not env.pedestrian.arrived:
            rule_says_walk = state[Obs.TTC] >= 3.0 or -state[Obs.DX] >= 4.0
            assert (ped_action == PedestrianAction.WALK) == rule_says_walk
            if rule_says_walk:
                started_at = state
            else:
                speeds_waiting.append(env.av.speed)
        elif was_walking:
            assert ped_action == PedestrianAction.WALK
        (obs_av, obs_ped), _, terminated, truncated, info = env.step((av_action, ped_action))
        if was_walking and env.av.position[0] + 2.5 < 0.0 and av_action < AVAction.COAST:
            slowed = True
        if terminated or truncated:
            break
    assert not info["collision"] and started_at is not None
    if ttc_init < 3.0:
        assert speeds_waiting and all(abs(v - 50 / 3.6) <= 0.3 + 1e-9 for v in speeds_waiting)
        assert -started_at[Obs.DX] >= 4.0 and not slowed
    else:
        assert started_at[Obs.TTC] >= 3.0 and slowed


class _Returns:
    """A policy answering every observation with ``value``."""

    def __init__(self, value: object, action_space: object = None) -> None:
        self.value = value
        if action_space is not None:
            self.action_space = action_space

    def predict(self, obs: object, deterministic: bool = True) -> tuple[object, None]:
        n = len(obs) if getattr(obs, "ndim", 1) > 1 else 1  # type: ignore[arg-type]
        value = self.value(n) if callable(self.value) else self.value
        return value, None


@pytest.mark.parametrize(
    "value",
    [
        0.7,  # a float is not rounded to 0
        1.9,
        lambda n: [0] * (n + 1),  # more actions than observations: not the first
        7,  # out of the AV's range
        -1,
        "go",
        None,
    ],
)
def test_bad_policy_outputs_are_refused_naming_the_policy(value: object) -> None:
    from highway_crosswalk.evaluation.evaluator import evaluate

    with pytest.raises(ValueError, match=r"The av policy _Returns returned .* integer action"):
        evaluate("1", ped_noise=0.0, episodes=3, av_model=_Returns(value), progress=False)
    env = gym.make("crosswalk-pedestrian-v0", config={"av_policy": _Returns(value)})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="The av policy _Returns returned"):
        env.step(0)


def test_a_model_of_the_other_agent_is_refused() -> None:
    from gymnasium import spaces

    from highway_crosswalk.evaluation.evaluator import evaluate

    pedestrian_model = _Returns(0, action_space=spaces.Discrete(2))
    with pytest.raises(ValueError, match="acts in 2 actions; the av has 6"):
        evaluate("1", ped_noise=0.0, episodes=3, av_model=pedestrian_model, progress=False)
    with pytest.raises(ValueError, match="acts in 2 actions; the av has 6"):
        gym.make("crosswalk-pedestrian-v0", config={"av_policy": pedestrian_model}).reset(seed=0)


_OUTPUTS = st.one_of(
    st.integers(-3, 8),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.none(),
    st.text(max_size=2),
    st.lists(st.integers(-1, 6), max_size=3),
    st.lists(st.floats(-1, 7), min_size=1, max_size=2).map(np.asarray),
    st.integers(0, 5).map(np.int64),
)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(value=_OUTPUTS)
def test_any_policy_output_runs_to_the_episode_end_or_is_refused_naming_the_policy(value):
    env = gym.make("crosswalk-pedestrian-v0", config={"av_policy": _Returns(value)})
    env.reset(seed=0)
    limit = int(round(env.unwrapped.config["timeout"] * env.unwrapped.config["policy_frequency"]))
    try:
        for _ in range(limit):
            obs, reward, terminated, truncated, _ = env.step(0)
            assert np.isfinite(obs).all() and np.isfinite(reward)
            if terminated or truncated:
                break
    except ValueError as error:
        assert "The av policy _Returns returned" in str(error), error
        return
    assert terminated or truncated, value
