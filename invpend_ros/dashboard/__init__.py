"""Live web dashboard of the loop: an rclpy node and an aiohttp server (docs/dashboard.md)."""
