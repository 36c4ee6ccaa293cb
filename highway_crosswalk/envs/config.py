"""The crosswalk scenario's configuration surface: every key, its unit, default and check.

One table (:data:`CONFIG_KEYS`) drives the environment's ``default_config()``, the validation
of user configurations and the configuration table in the docs. Keys inherited from
highway-env's ``AbstractEnv`` that this scenario uses (rendering, frequencies) are listed too,
so that a typo in any key raises instead of being silently ignored.
"""

from __future__ import annotations

import copy
import difflib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from highway_crosswalk.envs.config_checks import (
    ConfigKey,
    boolean,
    choice,
    int_in,
    is_number,
    is_sequence,
    number,
    number_range,
    numbers_in,
    optional_bool,
    pair_of_numbers,
)
from highway_crosswalk.envs.street import STREET_KEYS, is_default_street
from highway_crosswalk.envs.traffic import MAX_PER_LANE, TRAFFIC_KEY

#: Agents that can be controlled from outside the environment.
CONTROLLED_CHOICES = ("av", "pedestrian", "both")
#: The level-1 AV's rule: the best response to a walking pedestrian
#: (:class:`~highway_crosswalk.envs.rules.AVBestResponse`).
BEST_RESPONSE = "best_response"
#: The level-1 pedestrian's rule: walk once TTC >= 3 s
#: (:class:`~highway_crosswalk.envs.rules.PedestrianTTCRule`).
TTC_RULE = "ttc_rule"
#: The AV's rule on a street with several pedestrians and parked cars: the best response to
#: each pedestrian it sees, slowed near parked cars
#: (:class:`~highway_crosswalk.envs.rules.CautiousAV`).
CAUTIOUS = "cautious"
#: Names of the built-in AV rule policies (see :mod:`highway_crosswalk.envs.rules`).
AV_RULES = (BEST_RESPONSE, CAUTIOUS)
#: Names of the built-in pedestrian rule policies (see :mod:`highway_crosswalk.envs.rules`).
PEDESTRIAN_RULES = (TTC_RULE,)
#: Sidewalks a pedestrian can start on, as seen by the AV driving along +x.
SIDES = ("left", "right")
#: Where a walking pedestrian may stop (``wait``): anywhere (the decided model), only before
#: it has stepped onto the carriageway, or nowhere once it walks (as the rule pedestrian).
PEDESTRIAN_STOPS = ("anywhere", "sidewalk", "never")

#: The paper's observation (10 numbers per controlled agent): the default ``observation`` type.
CROSSWALK_OBSERVATION = "CrosswalkObservation"
#: Observation types of the ``observation`` key: the paper's, then highway-env's own
#: (``observation_factory``) that make sense for the AV; these need ``controlled='av'``.
OBSERVATION_TYPES = (
    CROSSWALK_OBSERVATION,
    "Kinematics",
    "OccupancyGrid",
    "GrayscaleObservation",
    "TimeToCollision",
)
#: The paper's discrete actions (the AV's six accelerations, the pedestrian's wait / walk):
#: the default ``action`` type.
CROSSWALK_ACTION = "CrosswalkAction"
#: Action types of the ``action`` key: the paper's, then highway-env's ``ContinuousAction``
#: (acceleration only, within the paper's range; needs ``controlled='av'``).
ACTION_TYPES = (CROSSWALK_ACTION, "ContinuousAction")
#: The paper's acceleration range [m/s^2]: the AV's hardest braking and strongest acceleration.
ACCELERATION_RANGE = (-9.8, 3.0)

#: Fixed constants that scale each observation component to about [-1, 1]:
#: TTC [s], |v_ped| [m/s], |v_walk| [m/s], |v_AV| [m/s], |a_AV| [m/s^2], dx [m], dy [m],
#: PDTC [m], b [m], side [-]. The learner sees ``z / scale``.
DEFAULT_OBSERVATION_SCALE = (10.0, 2.0, 2.0, 20.0, 10.0, 80.0, 10.0, 10.0, 10.0, 1.0)


#: Where an exploring start puts the AV (``exploring_positions``).
EXPLORING_POSITIONS = ("ttc", "uniform")
#: The largest rendered frame side [px]: an 8K frame; larger ones exhaust memory in pygame.
MAX_SCREEN_SIDE = 8192
#: The highest simulation or decision frequency [Hz]: a 1 ms step.
MAX_FREQUENCY = 1000


def _sides(value: Any) -> str | None:
    if is_sequence(value) and all(v in SIDES for v in value):
        return None
    return f"a non-empty sequence drawn from {SIDES}"


def _policy(rules: Sequence[str]):
    def check(value: Any) -> str | None:
        if isinstance(value, str):
            return (
                None
                if value in rules
                else f"a rule name in {tuple(rules)} or an object with predict()"
            )
        if callable(getattr(value, "predict", None)):
            return None
        return (
            f"a rule name in {tuple(rules)} or an object with SB3's predict(obs, deterministic=...)"
        )

    return check


def _scale(value: Any) -> str | None:
    if is_sequence(value, 10) and all(is_number(v) and v > 0 for v in value):
        return None
    return "a sequence of 10 positive numbers, one per observation component"


def _typed(types: Sequence[str]):
    """A dict with a ``"type"`` in ``types`` (highway-env's ``observation`` / ``action`` keys)."""

    def check(value: Any) -> str | None:
        if isinstance(value, Mapping) and value.get("type") in types:
            return None
        return f"a dict with a 'type' in {tuple(types)}"

    return check


def _action_problem(action: Mapping[str, Any]) -> str | None:
    """What is wrong with a ``ContinuousAction`` config for the scenario's AV, or None."""
    if action.get("lateral", False) or not action.get("longitudinal", True):
        return "'lateral': False and 'longitudinal': True (the AV never steers)"
    if action.get("dynamical", False) or action.get("speed_range") is not None:
        return "no 'dynamical' or 'speed_range' (they change the AV's dynamics)"
    low, high = ACCELERATION_RANGE
    if not action.get("clip", True):
        return (
            "'clip': True, its default (unclipped, an action beyond [-1, 1] commands an "
            f"acceleration past the paper's [{low}, {high}] m/s^2)"
        )
    if number_range(low, high)(action.get("acceleration_range", ACCELERATION_RANGE)) is not None:
        return f"an 'acceleration_range' (low, high) within the paper's [{low}, {high}] m/s^2"
    return None


_noise = number(0.0, 10.0)

#: Every key of the crosswalk configuration, in documentation order.
CONFIG_KEYS: tuple[ConfigKey, ...] = (
    # Who is controlled, and who follows which policy.
    ConfigKey(
        "controlled",
        "av",
        "-",
        "Agent(s) acting through `step()`: 'av' (crosswalk-v0), "
        "'pedestrian' (crosswalk-pedestrian-v0) or 'both' (crosswalk-multi-agent-v0).",
        choice(CONTROLLED_CHOICES),
    ),
    ConfigKey(
        "av_policy",
        "best_response",
        "-",
        "Policy of the AV when it is not controlled: a rule "
        "name or any object with SB3's `predict(obs, deterministic=...)` (a trained model).",
        _policy(AV_RULES),
    ),
    ConfigKey(
        "pedestrian_policy",
        "ttc_rule",
        "-",
        "Policy of the pedestrian when it is not "
        "controlled: a rule name or any object with SB3's `predict`.",
        _policy(PEDESTRIAN_RULES),
    ),
    # Perception.
    ConfigKey(
        "observation",
        {"type": CROSSWALK_OBSERVATION},
        "-",
        "highway-env's observation config: 'CrosswalkObservation' is the paper's (every id), "
        "and with 'pedestrians_count' (1-8) the AV's slots on a street (with 'unseen': "
        "'absent' or 'last_seen', 'vehicles_count', 'goal_distance'; docs/street.md); "
        "with controlled='av', 'Kinematics', 'OccupancyGrid', 'GrayscaleObservation' and "
        "'TimeToCollision' are highway-env's types, built by its `observation_factory` with "
        "the other entries of the dict as arguments.",
        _typed(OBSERVATION_TYPES),
    ),
    ConfigKey(
        "action",
        {"type": CROSSWALK_ACTION},
        "-",
        "highway-env's action config: 'CrosswalkAction' is the paper's discrete actions (every "
        "id); with controlled='av', 'ContinuousAction' is highway-env's Box(-1, 1, (1,)) mapped "
        "linearly onto `acceleration_range` (default and bound: the paper's [-9.8, 3] m/s^2), "
        "with 'lateral': False (no steering); an action outside [-1, 1] is clipped ('clip': "
        "False is refused).",
        _typed(ACTION_TYPES),
    ),
    ConfigKey(
        "av_noise",
        0.05,
        "-",
        "alpha_AV: std of the AV's multiplicative observation noise, "
        "z = (1 + n) s with n ~ N(0, alpha^2).",
        _noise,
    ),
    ConfigKey(
        "pedestrian_noise",
        0.0,
        "-",
        "alpha_ped: std of the pedestrian's multiplicative observation noise.",
        _noise,
    ),
    ConfigKey(
        "normalize_observation",
        True,
        "-",
        "Divide each observation component by "
        "`observation_scale`, so learners see values of about [-1, 1].",
        boolean,
    ),
    ConfigKey(
        "observation_scale",
        DEFAULT_OBSERVATION_SCALE,
        "per component",
        "Scale of [TTC s, |v_ped| m/s, |v_walk| m/s, |v_AV| m/s, |a_AV| m/s^2, dx m, dy m, "
        "PDTC m, b m, side].",
        _scale,
    ),
    ConfigKey(
        "ttc_max",
        10.0,
        "s",
        "TTC_max: the TTC observation is clipped to [-TTC_max, TTC_max].",
        number(0.0, 60.0, low_open=True),
    ),
    # Collision.
    ConfigKey(
        "collision_margin",
        0.5,
        "m",
        "eta: the AV's footprint is grown by this margin on all "
        "sides for the collision test (0.5 in evaluation, 1.5 while level-2 agents train).",
        number(0.0, 100.0),
    ),
    # Scenario distributions.
    ConfigKey(
        "initial_speed_range",
        (30.0, 50.0),
        "km/h",
        "v_AV at reset ~ U(low, high).",
        number_range(0.0, 144.0),
    ),
    ConfigKey(
        "initial_ttc_range",
        (1.0, 5.0),
        "s",
        "TTC_init ~ U(low, high); the AV starts TTC_init * v_AV before the crossing line.",
        number_range(0.0, 60.0),
    ),
    ConfigKey(
        "exploring_starts",
        0.0,
        "-",
        "A training device, not the paper's start: the probability that an episode starts the "
        "AV at v_AV ~ U(0, high of initial_speed_range), placed by `exploring_positions`, so "
        "that slow and standing AVs near the crossing are not rare in training. Validations "
        "and evaluations of a run always start as the paper (0).",
        number(0.0, 1.0),
    ),
    ConfigKey(
        "exploring_positions",
        "ttc",
        "-",
        "Where an exploring start puts the AV: 'ttc' (TTC_init * v_AV before the line, its "
        "front never past it) or 'uniform' (its centre uniformly between the paper's farthest "
        "start, high TTC_init * high v_AV before the line, and its goal past it).",
        choice(EXPLORING_POSITIONS),
    ),
    ConfigKey(
        "street_widths",
        (6.0, 7.5),
        "m",
        "b: street width, drawn uniformly from these values (one lane to a wide avenue).",
        numbers_in(2.0, 50.0),
    ),
    ConfigKey(
        "walking_speeds",
        (1.16, 1.38, 1.47, 1.53, 1.55),
        "m/s",
        "v_walk: the pedestrian's walking speed, drawn uniformly from these values (a walk, "
        "not a sprint).",
        numbers_in(0.0, 5.0, low_open=True),
    ),
    ConfigKey("sides", SIDES, "-", "Sidewalks the pedestrian starts on, drawn uniformly.", _sides),
    ConfigKey(
        "pedestrian_curb_distance",
        0.5,
        "m",
        "zeta_ped: the pedestrian starts this far from "
        "its curb and arrives this far beyond the far curb.",
        number(0.0, 50.0),
    ),
    ConfigKey(
        "pedestrian_stops",
        "anywhere",
        "-",
        "Where a walking pedestrian may stop (its `wait`): 'anywhere' (the model as decided), "
        "'sidewalk' (once on the carriageway it walks on to its goal) or 'never' "
        "(once it walks it walks on, as the paper's rule pedestrian does).",
        choice(PEDESTRIAN_STOPS),
    ),
    ConfigKey(
        "av_goal_distance",
        10.0,
        "m",
        "zeta_AV: the AV arrives when its centre has passed the crossing line by this distance.",
        number(0.0, 1000.0, low_open=True),
    ),
    # More of the street (highway_crosswalk.envs.street): the paper's empty street by default.
    *STREET_KEYS,
    TRAFFIC_KEY,
    ConfigKey(
        "speed_limit",
        50.0,
        "km/h",
        "v_limit: the AV is penalised above it; the best-response rule drives at it.",
        number(0.0, 144.0, low_open=True),
    ),
    ConfigKey(
        "timeout",
        15.0,
        "s",
        "nu: the episode is truncated (not terminated) at this time.",
        number(0.0, 3600.0, low_open=True),
    ),
    ConfigKey(
        "duration",
        15.0,
        "s",
        "highway-env's name for `timeout` (its episode length in seconds): setting either "
        "sets both.",
        number(0.0, 3600.0, low_open=True),
    ),
    # Rewards.
    ConfigKey(
        "av_step_penalty",
        0.01,
        "-",
        "tau_AV: subtracted from the AV's reward every step until it arrives.",
        number(0.0, 1000.0),
    ),
    ConfigKey(
        "av_collision_penalty",
        10.0,
        "-",
        "beta_AV: subtracted on a collision.",
        number(0.0, 1000.0),
    ),
    ConfigKey(
        "av_speeding_penalty",
        0.05,
        "-",
        "psi_AV: subtracted on a step that starts above the speed limit.",
        number(0.0, 1000.0),
    ),
    ConfigKey(
        "pedestrian_step_penalty",
        0.01,
        "-",
        "tau_ped: subtracted from the pedestrian's reward every step until it arrives.",
        number(0.0, 1000.0),
    ),
    ConfigKey(
        "pedestrian_collision_penalty",
        10.0,
        "-",
        "beta_ped: subtracted on a collision.",
        number(0.0, 1000.0),
    ),
    # Simulation and rendering (keys of highway-env's AbstractEnv).
    ConfigKey(
        "simulation_frequency",
        10,
        "Hz",
        "Integration steps per second: an integer multiple of `policy_frequency` (the paper's: "
        "equal, one integration step per decision); a multiple k integrates k steps per "
        "decision, checking collisions and arrivals after each.",
        int_in(1, MAX_FREQUENCY),
    ),
    ConfigKey("policy_frequency", 10, "Hz", "Decisions per second.", int_in(1, MAX_FREQUENCY)),
    ConfigKey(
        "manual_control",
        False,
        "-",
        "highway-env's keyboard control: with render_mode='human', the controlled agent acts "
        "from the keys held in the window, not from step()'s action (the AV: arrow keys, "
        "SPACE = -9.8 m/s^2, or 1-6; the pedestrian: SPACE held = walk); crosswalk-v0 and "
        "crosswalk-pedestrian-v0 with the paper's actions.",
        boolean,
    ),
    ConfigKey(
        "show_trajectories",
        False,
        "-",
        "Draw the road users' recent positions (highway-env's history: the last 2 s, 3 a "
        "second) on rendered frames.",
        boolean,
    ),
    ConfigKey("screen_width", 600, "px", "Width of rendered frames.", int_in(1, MAX_SCREEN_SIDE)),
    ConfigKey("screen_height", 200, "px", "Height of rendered frames.", int_in(1, MAX_SCREEN_SIDE)),
    ConfigKey(
        "scaling",
        None,
        "px/m",
        "Zoom of the rendered frames; None fits the crossing and the "
        "AV's start into the frame at every reset.",
        lambda v: None if v is None or (is_number(v) and v > 0) else "None or a positive number",
    ),
    ConfigKey(
        "centering_position",
        (0.5, 0.5),
        "-",
        "Where the camera's centre lies in the frame, "
        "as fractions of width and height (highway-env's convention).",
        pair_of_numbers,
    ),
    ConfigKey(
        "offscreen_rendering",
        None,
        "-",
        "highway-env's switch; None derives it from render_mode ('rgb_array' renders offscreen).",
        optional_bool,
    ),
    ConfigKey(
        "real_time_rendering",
        None,
        "-",
        "With render_mode='human', wait so that the window plays in real time; None derives "
        "it from render_mode (True for 'human', as Gymnasium's render_fps asks).",
        optional_bool,
    ),
    ConfigKey(
        "render_agent",
        True,
        "-",
        "highway-env's switch: grab frames from the window in 'human' mode.",
        boolean,
    ),
    ConfigKey(
        "show_hud",
        True,
        "-",
        "Draw the heads-up text (time, speeds, TTC, actions) on frames.",
        boolean,
    ),
)

CONFIG_BY_NAME: dict[str, ConfigKey] = {key.name: key for key in CONFIG_KEYS}


def default_config() -> dict[str, Any]:
    """A fresh copy of the default configuration (tuples stay tuples)."""
    return {key.name: copy.deepcopy(key.default) for key in CONFIG_KEYS}


def check_keys(config: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` for a key that the crosswalk configuration does not know."""
    for name in config:
        if name not in CONFIG_BY_NAME:
            close = difflib.get_close_matches(str(name), CONFIG_BY_NAME, n=3)
            hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise ValueError(
                f"Unknown configuration key {name!r}.{hint} Allowed keys: {sorted(CONFIG_BY_NAME)}."
            )


#: Environment keys that shape a training only: a run's validations and evaluations (and
#: its videos and analyses) start from the paper's distributions whatever the run trained with.
TRAINING_ONLY_KEYS = ("exploring_starts", "exploring_positions")


def evaluation_options(env_options: Mapping[str, Any] | None) -> dict[str, Any]:
    """A run's environment keys as its evaluations have them: without
    :data:`TRAINING_ONLY_KEYS`."""
    return {
        key: value for key, value in (env_options or {}).items() if key not in TRAINING_ONLY_KEYS
    }


def validate_config(config: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` naming the first key whose value is not allowed.

    Checks each value on its own, then the constraints between keys.
    """
    check_keys(config)
    for name, value in config.items():
        problem = CONFIG_BY_NAME[name].check(value)
        if problem is not None:
            raise ValueError(f"Configuration key {name!r} got {value!r}; expected {problem}.")
    if "timeout" in config and "policy_frequency" in config:
        if config["timeout"] * config["policy_frequency"] < 1:
            raise ValueError(
                f"Configuration key 'timeout' got {config['timeout']!r}; expected at least one "
                f"decision step, {1 / config['policy_frequency']:g} s at policy_frequency "
                f"{config['policy_frequency']}."
            )
    if "simulation_frequency" in config and "policy_frequency" in config:
        if config["simulation_frequency"] % config["policy_frequency"]:
            raise ValueError(
                "Configuration key 'simulation_frequency' must be an integer multiple of "
                "'policy_frequency' (whole integration steps per decision); got "
                f"{config['simulation_frequency']} and {config['policy_frequency']}."
            )
    controlled = config.get("controlled", "av")
    observation, action = config.get("observation"), config.get("action")
    for name, value, default in (
        ("observation", observation, CROSSWALK_OBSERVATION),
        ("action", action, CROSSWALK_ACTION),
    ):
        if value is not None and value["type"] != default and controlled != "av":
            raise ValueError(
                f"Configuration key {name!r} got type {value['type']!r}, which only "
                f"crosswalk-v0 (controlled='av') supports; controlled={controlled!r} takes "
                f"{default!r}."
            )
    _check_street_observation(config)
    if config.get("manual_control") and (
        controlled == "both" or (action is not None and action["type"] != CROSSWALK_ACTION)
    ):
        raise ValueError(
            "Configuration key 'manual_control' drives one agent with the paper's actions "
            "(crosswalk-v0 or crosswalk-pedestrian-v0, action type 'CrosswalkAction'); got "
            f"controlled={controlled!r}, action={action!r}. Two players: highway-crosswalk play."
        )
    if action is not None and action["type"] == "ContinuousAction":
        problem = _action_problem(action)
        if problem is not None:
            raise ValueError(
                f"Configuration key 'action' got {dict(action)!r}; ContinuousAction needs "
                f"{problem}."
            )


#: The entries an ``observation`` dict of the paper's type may have besides its 'type'.
SLOT_OBSERVATION_KEYS = ("pedestrians_count", "unseen", "vehicles_count", "goal_distance")
#: What 'unseen' may be: the AV knows nothing of a hidden pedestrian, or its last sight.
UNSEEN_CHOICES = ("absent", "last_seen")


def _check_street_observation(config: Mapping[str, Any]) -> None:
    """The paper's observation type takes 'pedestrians_count' (slots, 1 to 8), 'unseen',
    'vehicles_count' (vehicle slots, 1 to 8, beside pedestrian slots) and 'goal_distance'
    (bool: the AV's distance to its goal among its own components); a street with more than
    the paper's pedestrian needs the slots."""
    observation = config.get("observation")
    if observation is None or observation["type"] != CROSSWALK_OBSERVATION:
        if "pedestrians" in config and "parked_cars" in config and observation is not None:
            if not is_default_street(config):
                raise ValueError(
                    "Configuration keys 'pedestrians', 'parked_cars' and 'traffic' describe a "
                    "street beyond the paper's; it is observed through the "
                    "'CrosswalkObservation' type with a 'pedestrians_count'; got observation "
                    f"{dict(observation)!r}."
                )
        return
    extra = sorted(set(observation) - {"type", *SLOT_OBSERVATION_KEYS})
    count = observation.get("pedestrians_count")
    problem = None
    if extra:
        problem = f"no keys but 'type' and {list(SLOT_OBSERVATION_KEYS)} (unknown: {extra})"
    elif count is not None and int_in(1, 8)(count) is not None:
        problem = "a 'pedestrians_count' (slots) that is an integer in [1, 8], or none"
    elif observation.get("unseen", "absent") not in UNSEEN_CHOICES:
        problem = f"an 'unseen' in {UNSEEN_CHOICES}"
    elif "unseen" in observation and count is None:
        problem = "'unseen' only with a 'pedestrians_count' (the paper's observation sees all)"
    elif observation.get("vehicles_count") is not None and (
        count is None or int_in(1, 2 * MAX_PER_LANE)(observation["vehicles_count"]) is not None
    ):
        problem = (
            f"a 'vehicles_count' (vehicle slots) that is an integer in [1, {2 * MAX_PER_LANE}], "
            "and only with a 'pedestrians_count'"
        )
    elif "goal_distance" in observation and (
        count is None or not isinstance(observation["goal_distance"], bool)
    ):
        problem = "a 'goal_distance' of True or False, and only with a 'pedestrians_count'"
    if problem is not None:
        raise ValueError(
            f"Configuration key 'observation' got {dict(observation)!r}; expected {problem}."
        )
    if count is None and "pedestrians" in config and "parked_cars" in config:
        if not is_default_street(config):
            raise ValueError(
                "Configuration key 'observation' is the paper's 10 numbers, which see one "
                "pedestrian on an open street; with several pedestrians, parked cars or "
                "traffic, give the AV slots: observation "
                "{'type': 'CrosswalkObservation', 'pedestrians_count': K} (K nearest first)."
            )


def updated_config(
    config: Mapping[str, Any], update: Mapping[str, Any], before: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """``config`` with ``update``, checked: each key of ``update`` (numpy scalars become Python
    numbers), then the whole; ``duration`` and ``timeout`` change together (:func:`same_duration`
    from their values ``before``, by default ``config``'s)."""
    validate_config(update)
    update = {k: v.item() if isinstance(v, np.generic) else v for k, v in update.items()}
    candidate = {**config, **same_duration(config if before is None else before, update)}
    validate_config(candidate)
    return candidate


def same_duration(current: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``update`` with ``duration`` (highway-env's name) and ``timeout`` as one key: set
    either, both change. Given both, the one that differs from ``current`` wins; both changed
    to different values is an error."""
    if "duration" not in update and "timeout" not in update:
        return dict(update)
    duration = update.get("duration", update.get("timeout"))
    timeout = update.get("timeout", duration)
    if duration != timeout:
        if duration != current["duration"] and timeout != current["timeout"]:
            raise ValueError(
                "Configuration keys 'duration' and 'timeout' are one key (highway-env's "
                f"name and the scenario's); got {duration!r} and {timeout!r}."
            )
        timeout = duration if duration != current["duration"] else timeout
    return {**update, "duration": timeout, "timeout": timeout}
