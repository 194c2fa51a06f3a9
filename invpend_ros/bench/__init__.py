"""Benchmarks: DDS latency floor and loop timing."""
