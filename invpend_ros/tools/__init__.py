"""
Run, record, summarise and plot invpend_ros simulations.

* :mod:`~invpend_ros.tools.harness` is the ``harness`` CLI: it runs a :mod:`.scenario`
  (parameters, overrides), starts the node :mod:`.processes`, records a :mod:`.session`,
  does the :mod:`.analysis` and writes the :mod:`.report` (files and the printed summary).
* :mod:`.record` is the in-process recorder node, :mod:`.table` the per-step table and its
  CSV, :mod:`.mcap_io` the MCAP files.
* :mod:`.summary` computes the run metrics from plain arrays (no ROS).
* :mod:`.plot` draws a run (``plot`` CLI); :mod:`.roa` sweeps the region of attraction.
* :mod:`.netns` runs the loop split across two network namespaces joined by a delayed link
  (:mod:`.netns_link`, :mod:`.netns_relay`) and sweeps the delay (:mod:`.netns_sweep`); root.
"""
