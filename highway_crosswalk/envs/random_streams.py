"""Counter-based random numbers for the vector environment: draw j of episode key k is a hash.

A vector of environments cannot step one ``numpy.random.Generator`` per environment without
a Python loop, and one generator for the whole batch would tie each environment's draws to
the batch it sits in. Here every number is a pure function of (episode key, draw index):
SplitMix64's output function on ``key + (index + 1) * golden``, which is SplitMix64's own
stream seeded with the key (Steele, Lea, Flood: "Fast splittable pseudorandom number
generators", OOPSLA 2014). So environment i of a batch draws the same numbers as it would
alone, whatever the batch size, and an episode's numbers do not depend on which draws are
skipped (an agent without noise draws nothing).

An episode's key is a hash of the environment's seed and the episode's index
(:func:`episode_keys`); :data:`START_DRAWS` indices are reserved for its starting state, and
step t of the episode uses ``START_DRAWS + t * STEP_DRAWS + agent * AGENT_DRAWS + j``.

A street beyond the paper's (:class:`StreetDraws`) lays its draws out otherwise after the
start: its layout's block of uniforms, then per step the AV's slot noise and each
pedestrian's noise. The paper's street keeps the layout above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # 2^64 / phi, SplitMix64's increment
_MIX_1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX_2 = np.uint64(0x94D049BB133111EB)
_SHIFTS = (np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11))
_TO_UNIT = 2.0**-53  # 53 random bits -> a double in [0, 1)
_MASK_64 = (1 << 64) - 1
_HALF = np.uint64(32)
_LOW_32 = np.uint64(0xFFFFFFFF)
_TO_UNIT_32 = 2.0**-32

#: Draw indices of an episode reserved for its starting state (width, side, walking speed,
#: exploring, speed, TTC, exploring position; one spare).
START_DRAWS = 8
#: Draws of one agent's observation noise per step: each gives a Box-Muller pair of normals,
#: for its 9 noisy components.
AGENT_DRAWS = 5
#: Draw indices of one step (both agents' noise).
STEP_DRAWS = 2 * AGENT_DRAWS


@dataclass(frozen=True)
class StreetDraws:
    """The draw indices of an episode on a street with several pedestrians or parked cars:
    the :data:`START_DRAWS` of the paper's start, ``layout`` uniforms of the street's layout
    (:class:`~highway_crosswalk.envs.street.LayoutDraws`), then per step the AV's slot noise
    (``av`` normals, from ``ceil(av / 2)`` draws) and each of the ``pedestrians``'
    (:data:`AGENT_DRAWS` draws each, for its 9 noisy components)."""

    layout: int
    av: int
    pedestrians: int

    @property
    def av_draws(self) -> int:
        """Draws of the AV's slot noise per step (Box-Muller pairs)."""
        return (self.av + 1) // 2

    @property
    def step_draws(self) -> int:
        """Draws of one step."""
        return self.av_draws + self.pedestrians * AGENT_DRAWS

    def step_first(self, steps: np.ndarray) -> np.ndarray:
        """The first draw index of step ``steps`` (the AV's noise; uint64)."""
        steps = np.asarray(steps, dtype=np.uint64)
        base = np.uint64(START_DRAWS + self.layout)
        return base + steps * np.uint64(self.step_draws)

    def pedestrian_first(self, steps: np.ndarray) -> np.ndarray:
        """The first draw index of each pedestrian's noise at step ``steps``: shape
        (len(steps), pedestrians), uint64."""
        offsets = self.av_draws + AGENT_DRAWS * np.arange(self.pedestrians, dtype=np.uint64)
        return self.step_first(steps)[:, None] + offsets[None, :].astype(np.uint64)


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's output function, in place on a uint64 array (wrapping arithmetic)."""
    s30, s27, s31, _ = _SHIFTS
    z ^= z >> s30
    z *= _MIX_1
    z ^= z >> s27
    z *= _MIX_2
    z ^= z >> s31
    return z


def episode_keys(seeds: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """The key of episode ``episodes[i]`` of the environment seeded ``seeds[i]`` (uint64).

    :param seeds: non-negative integer seeds (any size; taken modulo 2^64).
    :param episodes: episode indices (0 for the first episode after a seeded reset).
    """
    seeds = np.asarray(seeds, dtype=np.uint64)
    episodes = np.asarray(episodes, dtype=np.uint64)
    with np.errstate(over="ignore"):
        return _mix(_mix(seeds * _GOLDEN + _MIX_1) + (episodes + np.uint64(1)) * _GOLDEN)


def seed_to_uint64(seed: int) -> int:
    """A Python integer seed as the uint64 the streams take (negative seeds are refused by
    the caller; larger ones wrap)."""
    return int(seed) & _MASK_64


def uniforms(keys: np.ndarray, first: np.ndarray, count: int) -> np.ndarray:
    """Draws ``first[i] .. first[i] + count - 1`` of key ``keys[i]``, as doubles in [0, 1).

    :returns: an array of shape (len(keys), count).
    """
    keys = np.asarray(keys, dtype=np.uint64)
    first = np.asarray(first, dtype=np.uint64)
    index = first[:, None] + np.arange(1, count + 1, dtype=np.uint64)[None, :]
    with np.errstate(over="ignore"):
        z = keys[:, None] + index * _GOLDEN
        _mix(z)
    return (z >> _SHIFTS[3]).astype(np.float64) * _TO_UNIT


def standard_normals(keys: np.ndarray, first: np.ndarray, count: int) -> np.ndarray:
    """``count`` standard normal numbers per key (``count`` even), two from each of the draws
    ``first[i] .. first[i] + count / 2 - 1``: its high 32 bits give the Box-Muller radius
    (``u1`` in (0, 1), so never log(0); tails cut at 6.66 sigma), its low 32 bits the angle
    (computed in float32, whose trigonometry is several times faster than float64's; the
    numbers keep about 7 significant digits, more than a float32 observation holds).

    :returns: an array of shape (len(keys), count).
    """
    return standard_normal_rows(keys, first, count).T


def standard_normal_rows(keys: np.ndarray, first: np.ndarray, count: int) -> np.ndarray:
    """:func:`standard_normals`, transposed: shape (count, len(keys)), C-contiguous (number
    j of every key in row j, the layout the vector env's observations are built in)."""
    if count % 2:
        raise ValueError(f"standard_normals takes an even count (Box-Muller pairs); got {count}.")
    keys = np.asarray(keys, dtype=np.uint64)
    first = np.asarray(first, dtype=np.uint64)
    index = first[None, :] + np.arange(1, count // 2 + 1, dtype=np.uint64)[:, None]
    with np.errstate(over="ignore"):
        z = keys[None, :] + index * _GOLDEN
        _mix(z)
    high = (z >> _HALF).astype(np.float64)
    low = (z & _LOW_32).astype(np.float32)
    radius = np.sqrt(-2.0 * np.log((high + 0.5) * _TO_UNIT_32))
    angle = low * np.float32(2.0 * np.pi * _TO_UNIT_32)
    out = np.empty((count // 2, 2, len(keys)))
    np.multiply(radius, np.cos(angle), out=out[:, 0])
    np.multiply(radius, np.sin(angle), out=out[:, 1])
    return out.reshape(count, len(keys))


class EpisodeStream:
    """One episode's numbers, served through the ``numpy.random.Generator`` calls that
    :class:`~highway_crosswalk.envs.crosswalk_env.CrosswalkEnv` makes (its ``np_random``), so
    that the reference env replays an episode of the vector env: the same starting state, the
    same noise at every step.

    The starting state's draws come in the reference env's order: ``integers`` for the street
    width, side and walking speed (draws 0-2), ``random`` for exploring starts (draw 3, only
    asked when ``exploring_starts`` > 0), ``uniform`` for the AV's speed, TTC and exploring
    position (draws 4-6); each ``standard_normal((2, 9))`` is the next step's noise. On a
    street (``street``): ``random(size)`` is the layout's block, and each step's
    ``standard_normal(size)`` the AV's slot noise, then ``standard_normal((P, 9))`` the
    pedestrians' (which ends the step).

    :param key: the episode's key (:func:`episode_keys`).
    :param street: the street's draw layout (None: the paper's street).
    """

    def __init__(self, key: int | np.integer, street: StreetDraws | None = None) -> None:
        self.key = np.asarray([key], dtype=np.uint64)
        self.street = street
        self._start = uniforms(self.key, np.zeros(1, dtype=np.uint64), START_DRAWS)[0]
        self._served = {"integers": 0, "uniform": 0}
        self._step = 0

    def _start_draw(self, method: str, first: int, count: int) -> float:
        served = self._served[method]
        if served >= count:
            raise RuntimeError(f"EpisodeStream: more {method}() calls than a starting state makes.")
        self._served[method] = served + 1
        return float(self._start[first + served])

    def integers(self, high: int) -> int:
        """A uniform index in [0, high) (starting-state draws 0-2, in order)."""
        return min(int(self._start_draw("integers", 0, 3) * high), high - 1)

    def random(self, size: int | None = None) -> float | np.ndarray:
        """A uniform number in [0, 1): the exploring-starts draw (3); with ``size``, the
        street layout's block of ``size`` uniforms (the draws after the start)."""
        if size is None:
            return float(self._start[3])
        if self.street is None or size != self.street.layout:
            raise RuntimeError(f"EpisodeStream: random({size}) is no street layout's block.")
        return uniforms(self.key, np.full(1, START_DRAWS, dtype=np.uint64), size)[0]

    def uniform(self, low: float, high: float) -> float:
        """A uniform number in [low, high) (starting-state draws 4-6, in order)."""
        return low + (high - low) * self._start_draw("uniform", 4, 3)

    def standard_normal(self, shape: int | tuple[int, int]) -> np.ndarray:
        """Both agents' noise draws of the next step (0: the observation at reset); on a
        street, the AV's (``shape`` an int) or the pedestrians' (a pair)."""
        if self.street is not None:
            return self._street_normals(shape)
        assert not isinstance(shape, int)
        rows, columns = shape
        first = (
            START_DRAWS + self._step * STEP_DRAWS + np.arange(rows, dtype=np.uint64) * AGENT_DRAWS
        )
        self._step += 1
        normals = standard_normals(
            np.repeat(self.key, rows), first.astype(np.uint64), 2 * AGENT_DRAWS
        )
        return normals[:, :columns]

    def _street_normals(self, shape: int | tuple[int, int]) -> np.ndarray:
        street = self.street
        assert street is not None
        steps = np.full(1, self._step, dtype=np.uint64)
        if isinstance(shape, (int, np.integer)):
            if shape != street.av:
                raise RuntimeError(
                    f"EpisodeStream: {shape} AV normals; the street's are {street.av}."
                )
            first = street.step_first(steps)
            return standard_normals(self.key, first, 2 * street.av_draws)[0, :shape]
        rows, columns = shape
        if rows != street.pedestrians:
            raise RuntimeError(
                f"EpisodeStream: {rows} pedestrians; the street has {street.pedestrians}."
            )
        self._step += 1
        first = street.pedestrian_first(steps)[0]
        keys = np.repeat(self.key, rows)
        return standard_normals(keys, first, 2 * AGENT_DRAWS)[:, :columns]
