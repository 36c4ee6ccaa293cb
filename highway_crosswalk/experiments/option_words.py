"""A sweep series' train options in words, for legends, captions and tables.

results.csv and summary.csv name a series by its train options as ``key=value`` texts
(``"gamma=0.995 n_steps=5"``, :func:`highway_crosswalk.experiments.results.options_label`);
:func:`options_words` reads them as ``"γ = 0.995, 5-step returns"``. No matplotlib needed.
"""

from __future__ import annotations

import ast
import re
from typing import Any

#: How each model selection (the ``select`` option) reads in a legend.
SELECTION_WORDS = {
    "final": "final policies",
    "best": "best validation",
    "average": "weight average",
    "validated-average": "validated average",
}

#: Hyperparameters with a name of their own in a legend (with the separator before the value);
#: the others read as their key.
_OPTION_NAMES = {
    "exploration_final_eps": "ε floor ",
    "gamma": "γ = ",
    "tau": "τ = ",
    "learning_rate": "learning rate ",
    "advantage_learning": "advantage learning α = ",
    "av_noise": "AV noise ",
    "huber_delta": "Huber δ = ",
    "max_grad_norm": "gradient norm clip ",
}
#: ``False`` of these reads as "no ..."; ``True`` is the default and reads as nothing.
_SWITCH_WORDS = {
    "double_q": "no double Q",
    "dueling": "no dueling head",
    "combined_replay": "no combined replay",
}
#: Options whose value ``None`` reads as words ("" reads as nothing: their default).
_NONE_WORDS = {
    "exploration_zeta": "random actions per decision",
    "learning_rate_drop": "",
    "turns": "",
    "validate_every": "",
    "snapshot_every": "",
    "opponents": "",
    "ped_noise_mix": "",
    "random_action_probabilities": "",
}


def _count(value: str) -> str:
    """A count with thousands separators (``8000``: ``8,000``)."""
    try:
        return f"{int(value):,}"
    except ValueError:
        return value


def _levels(value: str) -> str:
    """``[0.0, 0.1, 0.5]`` as ``0, 0.1, 0.5``."""
    return ", ".join(_number(v.strip()) for v in value.strip("()[]").split(",") if v.strip())


def _learning_rate_drop(value: str) -> str:
    episode, _, factor = value.strip("()[]").partition(",")
    return f"step size × {_number(factor.strip())} from episode {episode.strip()}"


def _env_options(value: str) -> str:
    """``env_options`` (a dict, or pairs, as results.csv writes them) as ``env: key value``."""
    try:
        pairs = dict(ast.literal_eval(value))
    except (ValueError, SyntaxError, TypeError):
        return f"env {value}"
    shown = ", ".join(f"{k.replace('_', ' ')} {_number(str(v))}" for k, v in pairs.items())
    return f"env: {shown}" if shown else ""


#: Options with words of their own: a function of the value's text.
_OPTION_FORMATS: dict[str, Any] = {
    "select": lambda v: SELECTION_WORDS.get(v, f"selection {v}"),
    "exploration_zeta": lambda v: f"random actions held (μ = {_number(v)})",
    "learning_rate_drop": _learning_rate_drop,
    "n_steps": lambda v: f"{v}-step returns",
    "turns": lambda v: f"learners in turns of {v} episodes",
    "precision": lambda v: f"{v} products",
    "env_options": _env_options,
    "episodes": lambda v: f"{_count(v)} training episodes",
    "eval_episodes": lambda v: f"{_count(v)} evaluation episodes",
    "validation_episodes": lambda v: f"{_count(v)} validation episodes",
    "validate_every": lambda v: f"validation every {_count(v)} episodes",
    "snapshot_every": lambda v: f"snapshots every {_count(v)} episodes",
    "random_episodes": lambda v: f"{_count(v)} random episodes",
    "epsilon_decay_end": lambda v: f"ε decay until episode {_count(v)}",
    "net_arch": lambda v: "hidden layers " + " × ".join(_levels(v).split(", ")),
    "opponents": lambda v: f"trained against population {v}",
    "ped_noise_mix": lambda v: f"pedestrian noise drawn from {_levels(v)}",
    "random_action_probabilities": lambda v: f"random actions with p = {_levels(v)}",
}


def _number(text: str) -> str:
    try:
        return f"{float(text):g}"
    except ValueError:
        return text


def _option_words(key: str, value: str) -> str | None:
    """One train option in words, ``None`` where it reads as nothing."""
    if key in _SWITCH_WORDS:
        return None if value == "True" else _SWITCH_WORDS[key]
    if value == "None" and key in _NONE_WORDS:
        return _NONE_WORDS[key] or None
    if key in _OPTION_FORMATS:
        return str(_OPTION_FORMATS[key](value))
    return _OPTION_NAMES.get(key, key.replace("_", " ") + " ") + _number(value)


def split_options(options: str) -> dict[str, str]:
    """results.csv's ``options`` (``"gamma=0.995 n_steps=5"``) as ``{key: value}`` texts."""
    items = re.split(r" (?=[a-z_0-9]+=)", options.strip())
    return dict(item.partition("=")[::2] for item in items if item)


def options_words(options: str) -> str:
    """A series' train options, as results.csv and summary.csv give them
    (``"env_engine=vector eval_engine=vector select=validated-average"``), in words for a
    legend, a caption or a table: ``"validated average, vector engines"``. The selection comes
    first, the engines last; ``""`` (no option given) reads ``"defaults"``."""
    items = split_options(options)
    words = [_option_words("select", items.pop("select"))] if "select" in items else []
    engines = [items.pop(key, "reference") for key in ("env_engine", "eval_engine")]
    words += [_option_words(key, value) for key, value in items.items()]
    if engines == ["vector", "vector"]:
        words.append("vector engines")
    elif engines[0] != "reference":
        words.append(f"{engines[0]} training engine")
    elif engines[1] != "reference":
        words.append(f"{engines[1]} evaluation engine")
    return ", ".join(w for w in words if w) or "defaults"
