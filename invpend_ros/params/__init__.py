"""Parameters.

the schema (every row and default), params files, value checks, validated settings.
"""
