"""The shipped Foxglove layout (``share/invpend_ros/foxglove/invpend_layout.json``), as code.

Built with the SDK's ``foxglove.layouts`` on the topics of :mod:`foxglove_view`: a 3D panel
(``/scene`` and ``/tf`` in frame ``world``), plots of the angles (true, estimate ± 2σ for θ1),
of the cart position and force, of the latency, and the raw ``/diagnostics``.  Plots name up
to three links; the series of links a model lacks stay empty.  Regenerate the file with::

    python -m invpend_ros.nodes.viewers.foxglove_layout > viewers/invpend_layout.json
"""

from __future__ import annotations

import foxglove.layouts as fl

LINKS = 3


def _plot(title: str, *series: tuple[str, str]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=value, label=label, timestamp_method="receiveTime")
               for value, label in series],
        show_legend=True, is_synced=True, x_axis_val="timestamp"))


def _angles() -> fl.PlotPanel:
    true = [(f"/true_state.position[{k}]", f"θ{k} true") for k in range(1, LINKS + 1)]
    est = [("/state_estimate.position[1]", "θ1 estimate"),
           ("/state_estimate.position_lower[1]", "θ1 − 2σ"),
           ("/state_estimate.position_upper[1]", "θ1 + 2σ")]
    return _plot("angles [rad]", *true, *est)


def layout() -> fl.Layout:
    """Return the layout: 3D scene left, plots and diagnostics stacked on the right."""
    scene = fl.ThreeDeePanel(title="pendulum", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world",
        camera_state=fl.ThreeDeeCameraState(distance=5.0, phi=80.0, target=(0.0, 0.0, 0.5)),
        topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(frame_id="world", size=10.0)}))
    cart = _plot("cart [m] and force [N]", ("/true_state.position[0]", "x true"),
                 ("/state_estimate.position[0]", "x estimate"),
                 ("/force.wrench.force.x", "u"))
    latency = _plot("latency [µs]", ("/latency.p50_us", "p50"), ("/latency.p99_us", "p99"))
    diagnostics = fl.RawMessagesPanel(title="diagnostics", config=fl.RawMessagesConfig(
        topic_path="/diagnostics.status", expansion="all"))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=p) for p in (_angles(), cart, latency, diagnostics)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=right)]))


if __name__ == "__main__":
    import json

    print(json.dumps(json.loads(layout().to_json()), indent=2, ensure_ascii=False))
