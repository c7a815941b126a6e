"""The live view of a run in the browser, and the replay of a finished one (docs/running.md).

``formation run ... --view [PORT]`` serves a page on 127.0.0.1: the leader's and every
follower's path and pose with heading, the virtual leader and follower points, the
formation errors of every follower over time, each robot's link state with its fault
counts (``--robots``), and the run's time, real-time factor and lateness.
``formation view RESULTS_DIR`` serves the same page for a finished run, with a time slider.

* :mod:`.model`: who is drawn (:class:`.model.Layout`), one sample of the formation, the
  bounded history (:class:`.model.History`);
* :mod:`.live`: the run's ``on_step`` hook (:class:`.live.LiveSource`: copies the latest
  values into one slot when asked, nothing else) and the thread that turns them into
  updates at most :data:`.live.MAX_RATE` times a second (:class:`.live.Publisher`);
* :mod:`.linkstate`: the one function that reads the robot link's state and counts;
* :mod:`.server`: the HTTP page and the WebSocket (the ``websockets`` package, its
  threaded server), loopback unless asked otherwise;
* :mod:`.replay`: a results folder read back (:mod:`formation_fmu.cosim.rowfile`);
* ``static/``: the page (plain JavaScript and canvas, nothing from the network).
"""

#: The port of ``--view`` without one and of ``formation view`` (0: any free port, printed).
DEFAULT_PORT = 8765
