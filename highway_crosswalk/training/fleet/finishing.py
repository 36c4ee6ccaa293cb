"""The end of a fleet run: its models saved as its model selection asks, its final evaluation
and its status.json (:meth:`FleetTrainer._finish
<highway_crosswalk.training.fleet.trainer.FleetTrainer._finish>`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from highway_crosswalk.training.common import (
    AVERAGING,
    TrainingResult,
    final_evaluation,
    keep_validated_average,
    save_selected,
)
from highway_crosswalk.training.fleet.runs import RunState

if TYPE_CHECKING:
    from highway_crosswalk.training.fleet.trainer import FleetTrainer


def finish_run(
    trainer: FleetTrainer, state: RunState, session: float, until: float
) -> TrainingResult:
    """Save the run's models (its ``select``-ed ones), evaluate them and mark it finished.

    :param trainer: the fleet.
    :param state: the run, trained (or stopped).
    :param session: seconds the fleet trained in this session.
    :param until: when the training ended (Unix seconds, before the evaluations).
    """
    rundir, run = state.rundir, state.run
    # a stopped run has not reached the models it would average: its final ones
    select = "final" if state.stopped and trainer.select in AVERAGING else trainer.select
    best, episodes = state.best_episode, state.episodes
    paths = {
        a: save_selected(rundir, a, trainer.run_model(state, a), select, best, episodes)
        for a in state.agents
    }
    if select == "validated-average":
        keep_validated_average(
            rundir,
            state.setting,
            float(run.ped_noise),
            float(run.av_noise),
            int(run.seed),
            episodes,
            trainer.validation_episodes,
            trainer.env_options,
            trainer.eval_engine,
        )
    evaluation = None
    if trainer.eval_episodes > 0 and not state.stopped:
        evaluation = final_evaluation(
            state.setting,
            float(run.ped_noise),
            float(run.av_noise),
            int(run.seed),
            paths,
            trainer.eval_episodes,
            progress=False,
            env_options=trainer.env_options,
            engine=trainer.eval_engine,
        )
        rundir.write_eval(evaluation)
    rundir.write_status(
        state.done,
        state.episodes,
        not state.stopped,
        trainer="fleet",
        stopped=state.stopped,
        selected={
            "select": trainer.select,
            "episode": state.best_episode if trainer.select == "best" else state.done,
        },  # fmt: skip
        timesteps={
            a: int(trainer._learner(state, a)[0].num_timesteps[state.members[a]])
            for a in state.agents
        },
        last_session_seconds=round(session, 3),
        # the whole fleet's training time, over all its sessions, and when it ended
        train_seconds=round(trainer.seconds_before + session, 3),
        trained_until=round(until, 1),
    )
    return TrainingResult(rundir.path, state.done, paths, evaluation, finished=not state.stopped)


__all__ = ["finish_run"]
