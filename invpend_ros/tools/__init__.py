"""
Run, record, summarise and plot invpend_ros simulations.

* :mod:`invpend_ros.tools.harness` starts the ``plant``, ``estimator`` and ``controller``
  nodes as separate processes, records a run and writes its artefacts (``harness`` CLI).
* :mod:`invpend_ros.tools.record` is the in-process recorder node and the CSV / MCAP files.
* :mod:`invpend_ros.tools.summary` computes the run metrics from plain arrays (no ROS).
* :mod:`invpend_ros.tools.plot` draws a run (``plot`` CLI).
* :mod:`invpend_ros.tools.netns` runs the loop split across two network namespaces joined by
  a delayed link, and sweeps the delay (``python -m invpend_ros.tools.netns``; root only).
"""
