"""One decision's integration steps, and the checks after each: collisions, then arrivals.

The collision tests, in this order, on the state after each integration step:

- the AV and each pedestrian (the paper's test: the pedestrian's point strictly inside the
  AV's footprint grown by ``collision_margin``, while it is on the carriageway): the AV's
  collision (``env.collision``);
- the AV and each traffic vehicle (their footprints overlap): the AV's collision too;
- each traffic vehicle and each pedestrian (the paper's test with the vehicle's footprint):
  ``env.traffic_collision``, which ends the episode but is not the AV's.

The first collision found ends the decision's integration; arrivals are checked only without
one (an arrival's time is that of the decision step it happens in).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from highway_crosswalk.envs.road_users import is_collision

if TYPE_CHECKING:
    from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv


def integrate(env: CrosswalkEnv) -> None:
    """``simulation_frequency / policy_frequency`` integration steps of ``env.road``: before
    each, the traffic decides (highway-env's ``Road.act`` for its own vehicles: the AV and the
    pedestrians act once per decision, through ``step``); after each, :func:`check_events`,
    until a collision."""
    for _ in range(env._frames):
        if env.scene is not None:
            env.scene.drive()
        env.road.step(env._sim_dt)
        check_events(env)
        if env.collision or env.traffic_collision:
            break


def check_events(env: CrosswalkEnv) -> None:
    """After an integration step: the collision tests (the module docstring's), else the
    arrivals."""
    av, margin = env.av, env.config["collision_margin"]
    for index, ped in enumerate(env.pedestrians):
        env.collision = env.street.on_carriageway(ped.position[1]) and is_collision(
            av.position, ped.position, margin, av.LENGTH, av.WIDTH
        )
        if env.collision:
            av.crashed = ped.crashed = True
            if env.scene is not None:
                env.scene.hit = index
            return
    if env.scene is not None and env.scene.traffic and env.scene.check_traffic():
        return
    if not av.arrived and av.position[0] >= env.street.av_goal_x:
        av.arrived = True
        av.speed = 0.0
        env.av_time_to_goal = env.time
    for ped in env.pedestrians:
        if not ped.arrived and ped.crossing_direction * (ped.position[1] - ped.goal_y) >= 0:
            ped.arrived = True
            ped.set_walking(False)
            if ped is env.pedestrian:
                env.pedestrian_time_to_goal = env.time
