"""The shipped scenarios as :class:`~formation_fmu.scenarios.model.Scenario` objects.

Each is read from its file in this folder: ``paper.toml`` is the one
definition of the paper's system (Table 1 and section 4: a leader on a
straight line at 1 m/s, two followers holding rho_d = 2 m at phi_d = +pi/4 and
-pi/4, the gains and disturbance bounds of section 4, 0 to 20 s at 1 ms), and
the committed ``ssp/`` folder is written from it (``formation write-ssp paper ssp``).

Examples
--------
>>> PAPER.component("controller2").parameters["phi_d"]
-0.7853981633974483
>>> [c.name for c in PAPER.components]
['leader', 'follower1', 'follower2', 'controller1', 'controller2']
>>> len(PAPER.connections)
28
"""
from .reader import builtin

#: The paper's system, from paper.toml.
PAPER = builtin("paper").scenario
#: A column (follower2 follows follower1, 1.5 m behind each), from column.toml.
COLUMN = builtin("column").scenario
#: The scenarios the Python API names (all shipped files: :func:`~.reader.builtin_names`).
SCENARIOS = {PAPER.name: PAPER, COLUMN.name: COLUMN}
