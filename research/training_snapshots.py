"""Train runs as one fleet and keep each learner's model every few hundred episodes, then
evaluate every snapshot: when in training does a run learn, and does a good policy degrade?
And how far apart are a final policy's Q-values where it decides?

    python research/training_snapshots.py train --out DIR --run 1:0.1:7 --run 2:0.4:6 [--every 500]
    python research/training_snapshots.py evaluate --out DIR [--episodes 1000] [--workers 2]
    python research/training_snapshots.py qgaps --out DIR [--episodes 300] [--snapshot N]
    python research/training_snapshots.py timeouts --out DIR [--episodes 300] [--snapshot N]
    python research/training_snapshots.py train-timeouts --out DIR [--last 2000]
    python research/training_snapshots.py collisions --out DIR [--episodes 10000]
    python research/training_snapshots.py traces --out DIR [--episodes 2000] [--keep 5]
    python research/training_snapshots.py replays --out DIR [--episodes 10000]
    python research/training_snapshots.py average --out DIR --snapshots 6000 6500 7000 7500 8000

``--run SETTING:ALPHA_PED:SEED`` (repeatable). ``train`` writes the usual run directory per run
(DIR/<setting>_<alpha>_<seed>/: config.json, logs, final models, eval.json) plus
``snapshots/ep<N>_<agent>.zip``. ``evaluate`` writes DIR/snapshots.csv: one row per run and
snapshot with the evaluation's collision, timeout and arrival rates (eta = 0.5 m, fresh
episodes from the run's evaluation seed). ``qgaps`` plays greedy evaluation episodes with
each run's final models (or its snapshot after N episodes: DIR/qgaps_epN.json) and writes
DIR/qgaps.json: per agent, the gap between its best and
second-best Q-value (the margin by which observation noise must move them to flip the
action), over all its decisions, in the episodes that timed out (their last 5 s) and in the
2 s before a collision; with the share of decisions that changed from one step to the next.
``timeouts`` plays the same greedy episodes and writes DIR/timeouts.json: per run, how its
timed-out episodes end (the AV left after the pedestrian arrived, the pedestrian left on the
street after the AV arrived, ...; the left AV's speed and position); ``train-timeouts`` counts
the same from the training logs (DIR/train_timeouts.json). ``average`` evaluates
each run with its learners' weights averaged over the named snapshots (weight averaging, as
SWA), beside the last of them alone: DIR/averaged.csv. ``traces`` plays the greedy episodes
again and writes DIR/traces.json: for the collisions, how often each agent reversed its
decision (the AV between braking and accelerating, the pedestrian between waiting and walking)
in the 2 s before, against the same 2 s before the AV passes the line in the other episodes,
and a few collisions step by step. ``replays`` replays every collision of the final evaluation
step by step (DIR/replays.json): whether it came after the AV had stopped, or on its approach.
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch as th

from highway_crosswalk.agents import load_agent
from highway_crosswalk.envs.actions import AGENTS, AV_ACCELERATIONS
from highway_crosswalk.envs.config import evaluation_options
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.evaluation.evaluator import (
    episode_seed,
    evaluate,
    evaluation_config,
    resolve_policies,
)
from highway_crosswalk.training.fleet import FleetRun, train_fleet

COLUMNS = (
    "run",
    "setting",
    "ped_noise",
    "seed",
    "episode",
    "collision_rate",
    "timeout_rate",
    "av_arrival_rate",
    "ped_arrival_rate",
    "av_duration_mean",
    "ped_duration_mean",
)


def _parse_run(text: str) -> tuple[str, float, int]:
    try:
        setting, noise, seed = text.split(":")
        return setting.upper(), float(noise), int(seed)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SETTING:ALPHA_PED:SEED, got {text!r}") from None


def train(out: Path, runs: list[tuple[str, float, int]], episodes: int, every: int) -> None:
    fleet = [
        FleetRun(s, noise, seed=seed, out=out / f"{s}_{noise:g}_{seed}") for s, noise, seed in runs
    ]
    train_fleet(fleet, episodes=episodes, eval_episodes=1000, snapshot_every=every)


def _run_snapshot_rows(run_dir: Path, episodes: int) -> list[dict]:
    """Every snapshot of one run evaluated on ``episodes`` episodes (its evaluation seed)."""
    config = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
    points = sorted(
        {int(p.name[2:].split("_")[0]) for p in (run_dir / "snapshots").glob("ep*_av.zip")}
    )
    rows = []
    for episode in points:
        ped_model = run_dir / "snapshots" / f"ep{episode}_pedestrian.zip"
        result = evaluate(
            config["setting"],
            ped_noise=config["ped_noise"],
            av_noise=config["av_noise"],
            episodes=episodes,
            seed=config["seeds"]["evaluation"],
            av_model=str(run_dir / "snapshots" / f"ep{episode}_av.zip"),
            ped_model=str(ped_model) if ped_model.is_file() else None,
            env_config=evaluation_options(config.get("env_options")) or None,
            progress=False,
        )
        data = result.to_dict()
        rows.append(
            {
                "run": run_dir.name,
                "setting": config["setting"],
                "ped_noise": config["ped_noise"],
                "seed": config["seed"],
                "episode": episode,
                **{key: data[key] for key in COLUMNS[5:]},
            }
        )
        print(
            run_dir.name,
            episode,
            f"collisions {100 * data['collision_rate']:.2f} %",
            f"timeouts {100 * data['timeout_rate']:.2f} %",
            flush=True,
        )
    return rows


def evaluate_snapshots(out: Path, episodes: int, workers: int = 1) -> None:
    runs = [path.parent for path in sorted(out.glob("*/config.json"))]
    if workers > 1:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            per_run = list(pool.map(_run_snapshot_rows, runs, [episodes] * len(runs)))
    else:
        per_run = [_run_snapshot_rows(run, episodes) for run in runs]
    rows = [row for run_rows in per_run for row in run_rows]
    with (out / "snapshots.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def _gap(model, obs: np.ndarray) -> tuple[int, float]:
    """The greedy action for ``obs`` and the gap between the best and second-best Q-value."""
    with th.no_grad():
        q = model.q_net(th.as_tensor(obs[None], dtype=th.float32))[0].numpy()
    top = np.sort(q)
    return int(np.argmax(q)), float(top[-1] - top[-2])


def _model_file(run_dir: Path, agent: str, snapshot: int | None) -> Path:
    """The learner's final model (``snapshot`` None) or its snapshot after ``snapshot``
    episodes (the final model where the run ended there without a snapshot file)."""
    if snapshot is not None:
        path = run_dir / "snapshots" / f"ep{snapshot}_{agent}.zip"
        config = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
        if path.is_file() or snapshot != config["episodes"]:
            return path
    return run_dir / f"{agent}.zip"


def _run_models(run_dir: Path, snapshots: Sequence[int | None]) -> dict | None:
    """The run's learners from ``snapshots`` (None: the final model); several snapshots give
    each learner the mean of their online weights (weight averaging, as SWA). None where a
    file is missing."""
    setting = get_setting(
        json.loads((run_dir / "config.json").read_text(encoding="utf-8"))["setting"]
    )
    models = {}
    for agent in setting.learners:
        files = [_model_file(run_dir, agent, snapshot) for snapshot in snapshots]
        if not all(path.is_file() for path in files):
            return None
        loaded = [load_agent(path, agent=agent) for path in files]
        model = loaded[-1]
        if len(loaded) > 1:
            states = [m.q_net.state_dict() for m in loaded]
            mean = {key: sum(state[key] for state in states) / len(states) for key in states[0]}
            model.q_net.load_state_dict(mean)
            model.q_net_target.load_state_dict(mean)
        models[agent] = model
    return models


def _evaluated_runs(out: Path, snapshot: int | None, caller: str):
    """Each run of ``out`` with its learners (final or ``snapshot``): (run directory, config,
    learners by agent, an evaluation env, every agent's policy: the learners, or the
    setting's rule). Runs without those models are skipped."""
    for config_path in sorted(out.glob("*/config.json")):
        run_dir = config_path.parent
        config = json.loads(config_path.read_text(encoding="utf-8"))
        setting = get_setting(config["setting"])
        models = _run_models(run_dir, [snapshot])
        if models is None:
            continue
        env = CrosswalkEnv(
            config=evaluation_config(
                setting,
                config["ped_noise"],
                config["av_noise"],
                evaluation_options(config.get("env_options"))
                or None,  # the run's own environment keys
                caller,
            )
        )
        rules = resolve_policies(setting, models.get("av"), models.get("pedestrian"), env.config)
        policies = {
            agent: models.get(agent, rule) for agent, rule in zip(AGENTS, rules, strict=True)
        }
        yield run_dir, config, models, env, policies


def q_gaps(out: Path, episodes: int, snapshot: int | None = None) -> None:
    summary = {}
    for run_dir, config, models, env, policies in _evaluated_runs(out, snapshot, "q_gaps"):
        gaps: dict[str, dict[str, list[float]]] = {
            a: {"all": [], "timeout": [], "collision": []} for a in models
        }
        flips = {a: [0, 0] for a in models}
        outcomes = {"collision": 0, "timeout": 0, "episodes": episodes}
        for episode in range(episodes):
            env.reset(seed=episode_seed(config["seeds"]["evaluation"] + 7, episode))
            trace: dict[str, list[float]] = {a: [] for a in models}
            last = dict.fromkeys(models)
            done = truncated = False
            while not done:
                actions = []
                for agent in AGENTS:
                    obs = env.observe_agent(agent)
                    if agent in models:
                        action, gap = _gap(models[agent], obs)
                        active = not (env.av.arrived if agent == "av" else env.pedestrian.arrived)
                        if active:
                            trace[agent].append(gap)
                            if last[agent] is not None:
                                flips[agent][0] += int(action != last[agent])
                                flips[agent][1] += 1
                            last[agent] = action
                    else:
                        action = int(
                            np.asarray(policies[agent].predict(obs, deterministic=True)[0]).reshape(
                                -1
                            )[0]
                        )
                    actions.append(action)
                _, _, terminated, truncated, _ = env.step(tuple(actions))
                done = terminated or truncated
            for agent in models:
                gaps[agent]["all"] += trace[agent]
                if truncated:
                    gaps[agent]["timeout"] += trace[agent][-50:]
                if env.collision:
                    gaps[agent]["collision"] += trace[agent][-20:]
            outcomes["timeout"] += int(truncated)
            outcomes["collision"] += int(env.collision)
        summary[run_dir.name] = {
            "outcomes": outcomes,
            **{
                agent: {
                    **{f"gap_median_{k}": float(np.median(v)) if v else None for k, v in g.items()},
                    **{
                        f"gap_q10_{k}": float(np.quantile(v, 0.1)) if v else None
                        for k, v in g.items()
                    },
                    "decisions": len(g["all"]),
                    "action_changes": flips[agent][0] / max(flips[agent][1], 1),
                }
                for agent, g in gaps.items()
            },
        }
        print(run_dir.name, json.dumps(summary[run_dir.name]), flush=True)
    name = "qgaps.json" if snapshot is None else f"qgaps_ep{snapshot}.json"
    (out / name).write_text(json.dumps(summary, indent=2), encoding="utf-8")


def _greedy_actions(env: CrosswalkEnv, models: dict) -> tuple[int, ...]:
    """Both agents' greedy actions on their current observations (setting-1 runs: the rule
    pedestrian through the setting's policy)."""
    actions = []
    for agent in AGENTS:
        policy = models[agent]
        action = policy.predict(env.observe_agent(agent), deterministic=True)[0]
        actions.append(int(np.asarray(action).reshape(-1)[0]))
    return tuple(actions)


#: How a timed-out episode ended: which agent was left, and where.
TIMEOUT_KINDS = (
    "av left after the pedestrian arrived",
    "pedestrian left on the street after the av arrived",
    "pedestrian never started, the av arrived",
    "both on the way",
)


def _timeout_kind(env: CrosswalkEnv) -> str:
    pedestrian, av = env.pedestrian, env.av
    if pedestrian.arrived:
        return TIMEOUT_KINDS[0]
    if av.arrived:
        started = pedestrian.remaining_distance < env.street.crossing_distance - 1e-6
        return TIMEOUT_KINDS[1] if started else TIMEOUT_KINDS[2]
    return TIMEOUT_KINDS[3]


def timeouts(out: Path, episodes: int, snapshot: int | None = None) -> None:
    """DIR/timeouts.json (or timeouts_epN.json): per run, how its timed-out greedy evaluation
    episodes end (:data:`TIMEOUT_KINDS`), and for those where the AV is left: its speed and
    where it stands relative to the crossing line at the timeout."""
    summary = {}
    for run_dir, config, models, env, players in _evaluated_runs(out, snapshot, "timeouts"):
        kinds: Counter[str] = Counter()
        av_left: list[tuple[float, float]] = []  # (speed [m/s], x - crossing line [m])
        example = None  # the AV's Q-values at the end of the first episode it was left in
        collisions = 0
        for episode in range(episodes):
            env.reset(seed=episode_seed(config["seeds"]["evaluation"] + 11, episode))
            terminated = truncated = False
            while not (terminated or truncated):
                _, _, terminated, truncated, _ = env.step(_greedy_actions(env, players))
            collisions += int(env.collision)
            if truncated:
                kind = _timeout_kind(env)
                kinds[kind] += 1
                if not env.av.arrived:
                    av_left.append(
                        (float(env.av.speed), float(env.av.position[0] - env.street.crossing_x))
                    )
                if kind == TIMEOUT_KINDS[0] and example is None and "av" in models:
                    obs = env.observe_agent("av")
                    with th.no_grad():
                        q = models["av"].q_net(th.as_tensor(obs[None], dtype=th.float32))[0]
                    example = {
                        "episode": episode,
                        "av_x": av_left[-1][1],
                        "av_speed": av_left[-1][0],
                        "q_values": [round(float(v), 4) for v in q],
                        "greedy_action": int(q.argmax()),
                    }
        speeds = np.array([v for v, _ in av_left])
        offsets = np.array([x for _, x in av_left])
        summary[run_dir.name] = {
            "episodes": episodes,
            "collisions": collisions,
            "timeouts": sum(kinds.values()),
            "by_kind": {kind: kinds[kind] for kind in TIMEOUT_KINDS},
            "av_left_standing": int(np.sum(speeds < 0.05)) if av_left else 0,
            "av_left_speed_median": float(np.median(speeds)) if av_left else None,
            "av_left_before_line": int(np.sum(offsets < 0)) if av_left else 0,
            "av_left_x_median": float(np.median(offsets)) if av_left else None,
            "av_left_x_range": [float(offsets.min()), float(offsets.max())] if av_left else None,
            "av_left_example": example,
        }
        print(run_dir.name, json.dumps(summary[run_dir.name]), flush=True)
    name = "timeouts.json" if snapshot is None else f"timeouts_ep{snapshot}.json"
    (out / name).write_text(json.dumps(summary, indent=2), encoding="utf-8")


def _evaluated_like_the_run(config: dict, models: dict, episodes: int):
    """``models`` (learners by agent) evaluated as the run's final evaluation is: its
    setting, noises and environment keys, ``episodes`` episodes from its evaluation seed,
    eta = 0.5 m."""
    return evaluate(
        config["setting"],
        ped_noise=config["ped_noise"],
        av_noise=config["av_noise"],
        episodes=episodes,
        seed=config["seeds"]["evaluation"],
        av_model=models.get("av"),
        ped_model=models.get("pedestrian"),
        env_config=evaluation_options(config.get("env_options")) or None,
        progress=False,
    )


#: Bins of the true TTC [s] at which the pedestrian first chose to walk, for the collisions.
#: Under about 1 s an AV at 30-50 km/h can no longer stop before the crossing line (its
#: hardest brake, -9.8 m/s^2, after one 0.1 s decision); 3 s is the rule pedestrian's gap.
WALK_TTC_BINS = (("under 1 s", -np.inf, 1.0), ("1-3 s", 1.0, 3.0), ("3 s or more", 3.0, np.inf))


#: Finer bins of the same set-off TTC [s] for the risk each set-off took (all episodes).
SET_OFF_BINS = (
    ("after the AV's centre passed", -np.inf, 0.0),
    ("0-1 s", 0.0, 1.0),
    ("1-1.5 s", 1.0, 1.5),
    ("1.5-2 s", 1.5, 2.0),
    ("2-3 s", 2.0, 3.0),
    ("3 s or more", 3.0, np.inf),
)


def _risk_by_set_off(result) -> dict:
    """Per side and :data:`SET_OFF_BINS` bin, over every episode: how many set off there,
    how many of those collided, and their mean pedestrian time to goal [s] (the price of
    waiting longer, against the risk of going)."""
    walk_ttc = np.asarray(result.walk_ttc, dtype=float)
    hit = np.asarray(result.collided, dtype=bool)
    sides = np.asarray(result.sides)
    durations = np.asarray(result.ped_durations, dtype=float)
    table: dict = {}
    for side in sorted(set(sides.tolist())):
        rows = {}
        for name, low, high in SET_OFF_BINS:
            where = (sides == side) & (walk_ttc >= low) & (walk_ttc < high)
            arrived = where & ~np.isnan(durations)
            rows[name] = {
                "episodes": int(where.sum()),
                "collisions": int((where & hit).sum()),
                "ped_duration_mean": float(durations[arrived].mean()) if arrived.any() else None,
            }
        table[side] = rows
    return table


def collisions(out: Path, episodes: int) -> None:
    """DIR/collisions.json: per run, its greedy evaluation (``episodes`` episodes from the
    run's evaluation seed, eta = 0.5 m, as the final evaluation) and how its collisions came
    about: the true TTC at which the pedestrian first chose to walk (:data:`WALK_TTC_BINS`;
    under 1 s the AV could no longer stop), and from which side it started; and, over every
    episode, the risk each set-off took (:func:`_risk_by_set_off`)."""
    summary = {}
    for config_path in sorted(out.glob("*/config.json")):
        run_dir = config_path.parent
        config = json.loads(config_path.read_text(encoding="utf-8"))
        models = _run_models(run_dir, [None])
        if models is None:
            continue
        result = _evaluated_like_the_run(config, models, episodes)
        hit = np.asarray(result.collided, dtype=bool)
        ttc = np.asarray(result.walk_ttc)[hit]
        sides = np.asarray(result.sides)[hit]
        summary[run_dir.name] = {
            "episodes": episodes,
            "collisions": int(hit.sum()),
            "timeouts": int(result.timeouts),
            "walk_ttc": {
                name: int(np.sum((ttc >= low) & (ttc < high))) for name, low, high in WALK_TTC_BINS
            },
            "walk_ttc_median": float(np.nanmedian(ttc)) if hit.any() else None,
            "by_side": {side: int(np.sum(sides == side)) for side in sorted(set(sides.tolist()))},
            "walk_ttc_all_median": float(np.nanmedian(result.walk_ttc)),
            "risk_by_set_off": _risk_by_set_off(result),
        }
        print(run_dir.name, json.dumps(summary[run_dir.name]), flush=True)
    (out / "collisions.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")


#: Below this AV speed [m/s] an AV has stopped, or nearly (a crawl of 3.6 km/h).
STOPPED_SPEED = 1.0
#: One letter per AV action in a replay's action string (-9.8, -5.8, -3.8, 0, 1, 3 m/s^2).
AV_ACTION_LETTERS = "Bbd0+A"


def replays(out: Path, episodes: int) -> None:
    """DIR/replays.json: per run, its collisions in its greedy evaluation (as ``collisions``),
    each replayed step by step from its episode seed: the AV's start (speed, TTC_init), side
    and street width, the step the pedestrian first walked, the AV's lowest speed before the
    collision and its speed at it, and both agents' actions as strings (the AV's by
    :data:`AV_ACTION_LETTERS`, the pedestrian's 1 = walk). A collision is "after a stop" when
    the AV had slowed below :data:`STOPPED_SPEED` first (a low-speed negotiation), else "on
    the approach"."""
    summary = {}
    for run_dir, config, models, env, players in _evaluated_runs(out, None, "replays"):
        result = _evaluated_like_the_run(config, models, episodes)
        collided = np.flatnonzero(np.asarray(result.collided, dtype=bool))
        rows = []
        for episode in collided.tolist():
            env.reset(seed=episode_seed(config["seeds"]["evaluation"], episode))
            speed0 = float(env.av.speed)
            ttc0 = float(env.street.crossing_x - env.av.position[0]) / max(speed0, 1e-9)
            av_actions, ped_actions, speeds = [], [], []
            terminated = truncated = False
            while not (terminated or truncated):
                av_action, ped_action = _greedy_actions(env, players)
                av_actions.append(av_action)
                ped_actions.append(ped_action)
                speeds.append(float(env.av.speed))
                _, _, terminated, truncated, _ = env.step((av_action, ped_action))
            lowest = min(speeds)
            rows.append(
                {
                    "episode": episode,
                    "replayed_collision": bool(env.collision),
                    "side": env.side,
                    "width": env.street.width,
                    "av_speed_start_kmh": round(3.6 * speed0, 1),
                    "ttc_start": round(ttc0, 2),
                    "first_walk_step": ped_actions.index(1) if 1 in ped_actions else None,
                    "av_lowest_speed": round(lowest, 2),
                    "av_speed_at_collision": round(float(env.av.speed), 2),
                    "kind": "after a stop" if lowest < STOPPED_SPEED else "on the approach",
                    "av_actions": "".join(AV_ACTION_LETTERS[a] for a in av_actions),
                    "ped_actions": "".join(str(a) for a in ped_actions),
                }
            )
        kinds = [row["kind"] for row in rows]
        summary[run_dir.name] = {
            "episodes": episodes,
            "collisions": len(rows),
            "replayed": sum(row["replayed_collision"] for row in rows),
            "by_kind": {kind: kinds.count(kind) for kind in ("after a stop", "on the approach")},
            "collisions_replayed": rows,
        }
        print(run_dir.name, len(rows), summary[run_dir.name]["by_kind"], flush=True)
    (out / "replays.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")


def _reversals(signs: Sequence[int]) -> int:
    """How often a sequence of signs (-1, 0, +1; zeros skipped) changes sign."""
    nonzero = [x for x in signs if x != 0]
    return sum(1 for a, b in zip(nonzero, nonzero[1:], strict=False) if a != b)


def traces(out: Path, episodes: int, keep: int, last_seconds: float = 2.0) -> None:
    """DIR/traces.json: per run, its greedy evaluation episodes (eta = 0.5 m, from the run's
    evaluation seed as ``timeouts`` plays them) and, for the collisions, what each agent did
    in the last ``last_seconds`` before it: how often the AV switched between braking and
    accelerating, how often the pedestrian switched between waiting and walking, and whether
    the pedestrian stood still on the carriageway; the same counts over the same stretch of
    the episodes without a collision (their last ``last_seconds`` before the AV passed the
    crossing line), and the step-by-step of the first ``keep`` collisions."""
    steps_back = round(last_seconds / 0.1)
    summary = {}
    for run_dir, config, _, env, players in _evaluated_runs(out, None, "traces"):
        hit, passed, examples = [], [], []
        for episode in range(episodes):
            env.reset(seed=episode_seed(config["seeds"]["evaluation"] + 11, episode))
            rows: list[dict] = []
            crossed_at = None
            terminated = truncated = False
            while not (terminated or truncated):
                av_action, ped_action = _greedy_actions(env, players)
                street, av, ped = env.street, env.av, env.pedestrian
                y = float(ped.position[1])  # from its own curb (y = 0 or b), negative before it
                into_road = y if ped.crossing_direction > 0 else street.width - y
                rows.append(
                    {
                        "t": round(env.steps * 0.1, 1),
                        "av_to_line": round(float(street.crossing_x - av.position[0]), 2),
                        "av_speed": round(float(av.speed), 2),
                        "av_acceleration": float(AV_ACCELERATIONS[av_action]),
                        "ped_walks": bool(ped_action),
                        "ped_into_road": round(into_road, 2),
                        "ped_on_road": bool(street.on_carriageway(ped.position[1])),
                    }
                )
                if crossed_at is None and av.position[0] >= street.crossing_x:
                    crossed_at = len(rows)
                _, _, terminated, truncated, _ = env.step((av_action, ped_action))
            window = rows[-steps_back:] if env.collision else rows[:crossed_at][-steps_back:]
            counts = {
                "av_reversals": _reversals([int(np.sign(r["av_acceleration"])) for r in window]),
                "ped_reversals": _reversals([1 if r["ped_walks"] else -1 for r in window]),
                "ped_stood_on_road": any(r["ped_on_road"] and not r["ped_walks"] for r in window),
            }
            (hit if env.collision else passed).append(counts)
            if env.collision and len(examples) < keep:
                examples.append({"episode": episode, "width": env.street.width, "steps": window})

        def mean(rows: list[dict], key: str) -> float | None:
            return float(np.mean([r[key] for r in rows])) if rows else None

        summary[run_dir.name] = {
            "episodes": episodes,
            "collisions": len(hit),
            "last_seconds": last_seconds,
            **{
                f"{group}_{key}": mean(rows, key)
                for group, rows in (("collisions", hit), ("others", passed))
                for key in ("av_reversals", "ped_reversals", "ped_stood_on_road")
            },
            "examples": examples,
        }
        brief = {k: v for k, v in summary[run_dir.name].items() if k != "examples"}
        print(run_dir.name, json.dumps(brief), flush=True)
    (out / "traces.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")


def training_timeouts(out: Path, last: int) -> None:
    """DIR/train_timeouts.json: per run, its timed-out training episodes among the last
    ``last`` (from the episode logs), by which agent was left (:data:`TIMEOUT_KINDS`; a log
    does not say whether a pedestrian had started, so "the AV arrived" counts both)."""
    summary = {}
    for config_path in sorted(out.glob("*/config.json")):
        run_dir = config_path.parent
        logs = {}
        for agent in AGENTS:
            path = run_dir / f"{agent}_log.csv"
            if path.is_file():
                with path.open(encoding="utf-8") as handle:
                    logs[agent] = list(csv.DictReader(handle))[-last:]
        kinds: Counter[str] = Counter()
        for i, av in enumerate(logs["av"]):
            if av["timeout"] != "1":
                continue
            pedestrian = logs.get("pedestrian")
            if pedestrian is not None and pedestrian[i]["arrived"] == "1":
                kinds["av left after the pedestrian arrived"] += 1
            elif av["arrived"] == "1":
                kinds["pedestrian left after the av arrived"] += 1
            elif pedestrian is None:
                kinds["av left (rule pedestrian)"] += 1
            else:
                kinds["both on the way"] += 1
        summary[run_dir.name] = {"episodes": len(logs["av"]), "timeouts": dict(kinds)}
        print(run_dir.name, json.dumps(summary[run_dir.name]), flush=True)
    (out / "train_timeouts.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")


def averaged(out: Path, snapshots: Sequence[int], episodes: int) -> None:
    """DIR/averaged.csv: each run evaluated with its learners' online weights averaged over
    ``snapshots`` (their episodes; the run's last episode means its final model), beside the
    last of them alone, on the same ``episodes`` evaluation episodes."""
    rows = []
    for config_path in sorted(out.glob("*/config.json")):
        run_dir = config_path.parent
        config = json.loads(config_path.read_text(encoding="utf-8"))
        for label, points in (("last", [snapshots[-1]]), ("average", list(snapshots))):
            models = _run_models(run_dir, points)
            if models is None:
                break
            result = _evaluated_like_the_run(config, models, episodes).to_dict()
            rows.append(
                {
                    "run": run_dir.name,
                    "setting": config["setting"],
                    "ped_noise": config["ped_noise"],
                    "seed": config["seed"],
                    "models": label,
                    "snapshots": " ".join(str(p) for p in points),
                    "collision_rate": result["collision_rate"],
                    "timeout_rate": result["timeout_rate"],
                }
            )
            print(run_dir.name, label, points, f"collisions {100 * result['collision_rate']:.2f} %",
                  f"timeouts {100 * result['timeout_rate']:.2f} %", flush=True)  # fmt: skip
    with (out / "averaged.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train")
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--run", type=_parse_run, action="append", required=True, dest="runs")
    t.add_argument("--episodes", type=int, default=8000)
    t.add_argument("--every", type=int, default=500)
    e = sub.add_parser("evaluate")
    e.add_argument("--out", type=Path, required=True)
    e.add_argument("--episodes", type=int, default=1000)
    e.add_argument("--workers", type=int, default=1, help="processes, one run each at a time")
    g = sub.add_parser("qgaps")
    g.add_argument("--out", type=Path, required=True)
    g.add_argument("--episodes", type=int, default=300)
    g.add_argument("--snapshot", type=int, default=None, help="a snapshot's episode, not the final")
    o = sub.add_parser("timeouts")
    o.add_argument("--out", type=Path, required=True)
    o.add_argument("--episodes", type=int, default=300)
    o.add_argument("--snapshot", type=int, default=None, help="a snapshot's episode, not the final")
    c = sub.add_parser("collisions")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--episodes", type=int, default=10_000)
    r = sub.add_parser("traces")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--episodes", type=int, default=2000)
    r.add_argument("--keep", type=int, default=5, help="collisions kept step by step")
    p = sub.add_parser("replays")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--episodes", type=int, default=10_000)
    t2 = sub.add_parser("train-timeouts")
    t2.add_argument("--out", type=Path, required=True)
    t2.add_argument("--last", type=int, default=2000, help="the last episodes of each log")
    w = sub.add_parser("average")
    w.add_argument("--out", type=Path, required=True)
    w.add_argument(
        "--snapshots",
        type=int,
        nargs="+",
        required=True,
        help="the snapshots' episodes to average (the run's last: its final model)",
    )
    w.add_argument("--episodes", type=int, default=1000)
    args = parser.parse_args()
    if args.command == "train":
        train(args.out, args.runs, args.episodes, args.every)
    elif args.command == "evaluate":
        evaluate_snapshots(args.out, args.episodes, args.workers)
    elif args.command == "timeouts":
        timeouts(args.out, args.episodes, args.snapshot)
    elif args.command == "collisions":
        collisions(args.out, args.episodes)
    elif args.command == "replays":
        replays(args.out, args.episodes)
    elif args.command == "traces":
        traces(args.out, args.episodes, args.keep)
    elif args.command == "train-timeouts":
        training_timeouts(args.out, args.last)
    elif args.command == "average":
        averaged(args.out, args.snapshots, args.episodes)
    else:
        q_gaps(args.out, args.episodes, args.snapshot)


if __name__ == "__main__":
    main()
