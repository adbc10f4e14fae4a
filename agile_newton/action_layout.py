"""The layout of the PMTG action and of a gait program (the numbers, apart from the map they feed).

:mod:`agile_newton.pmtg` maps these to joint targets; :mod:`agile_newton.leap_program` modulates
a gait program over a gap.
"""

ACTION_DIM = 15
TG_ACTION_DIM = 3
"""Actions at the start of the action that set the trajectory generator's parameters ``(f, I, h)``;
the other ``ACTION_DIM - TG_ACTION_DIM`` are the residual joint offsets."""
ACTION_LAYOUT: dict[str, tuple[int, int]] = {
    "tg": (0, TG_ACTION_DIM),
    "residual": (TG_ACTION_DIM, ACTION_DIM),
}
"""The two parts of the action, ``name -> (start, stop)``: the TG parameters and the residuals."""
TG_STATE_DIM = 2
GAIT_DIM = 15
"""Numbers of a gait program (see :mod:`agile_newton.pmtg`)."""
GAIT_LAYOUT: tuple[str, ...] = (
    "frequency",
    "amplitude",
    "height",
    *(
        f"{pair}_{joint}_{term}"
        for pair in ("front", "rear")
        for joint in ("hip", "knee")
        for term in ("c", "cos", "sin")
    ),
)
"""Names of the gait program's numbers, in order."""
