"""ROS plumbing shared by the nodes.

lifecycle, parameters, diagnostics, messages, QoS, process main.
"""
