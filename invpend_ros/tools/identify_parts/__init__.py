"""Parts of the ``identify`` tool: reading a recording (MCAP, rosbag2) into arrays."""
