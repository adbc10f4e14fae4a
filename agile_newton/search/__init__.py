"""Open-loop searches over gait and leap programs as a library (``train.gait_search``, ``train.leap_search``).

- :mod:`~agile_newton.search.algorithm`: the ask/tell interface every algorithm has, the archive of
  scored programs, and the algorithms by name (``make_algorithm``, ``algorithm_from_state``);
- :mod:`~agile_newton.search.cem`: the cross-entropy method; :mod:`~agile_newton.search.cma_es`:
  CMA-ES through the ``cma`` library; both with their whole state as plain data;
- :mod:`~agile_newton.search.program_file`: the program file (a search's ``best.json``), read and
  written;
- :mod:`~agile_newton.search.starts`: the perturbed starts every program runs from;
- :mod:`~agile_newton.search.gait_runner` and :mod:`~agile_newton.search.leap_runner`: gait and
  leap programs run in one batched world, and scored;
- :mod:`~agile_newton.search.mentor_checkpoint`: the mentor's checkpoint in the leap search, the
  population in mentor groups under PBT.
"""
