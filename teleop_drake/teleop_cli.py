"""Placeholder."""

def register(subparsers):
    pass
