"""Shared pytest configuration: keep DDS on loopback and isolate each session's domain."""

import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if os.environ.get('INVPEND_TEST_DOMAIN_ID'):
    os.environ['ROS_DOMAIN_ID'] = os.environ['INVPEND_TEST_DOMAIN_ID']
else:
    # 1..101: never the default domain 0, and within FastDDS' safe port range.
    os.environ['ROS_DOMAIN_ID'] = str(os.getpid() % 101 + 1)


def pytest_configure(config):
    """Register the project's markers."""
    config.addinivalue_line('markers', 'linter: static code checks (flake8, pep257)')
    config.addinivalue_line('markers', 'ros: tests that start rclpy / DDS participants')
    config.addinivalue_line('markers', 'flake8: flake8 check')
    config.addinivalue_line('markers', 'pep257: pep257 check')
    config.addinivalue_line('markers', 'slow: tests that take more than a few seconds')
