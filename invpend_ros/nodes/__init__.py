"""ROS 2 shells around the pure-numpy core: plant, estimator and controller nodes."""
