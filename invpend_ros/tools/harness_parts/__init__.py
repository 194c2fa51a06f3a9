"""The harness's parts.

the scenario, node processes, the recorder, the table, MCAP, verdicts, files.
"""
