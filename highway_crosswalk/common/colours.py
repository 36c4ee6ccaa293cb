"""The figures' colours: Okabe and Ito's palette, told apart with every common colour-vision
deficiency (Okabe & Ito, *Color Universal Design*, 2008; Wong, *Nature Methods* 8, 441,
2011). One source for the analysis figures (``evaluation/``) and the sweep's and demo's
(``experiments/``); no matplotlib needed."""

from __future__ import annotations

#: The eight colours, by their names in Okabe and Ito's table.
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "bluish green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish purple": "#CC79A7",
}

__all__ = ["OKABE_ITO"]
