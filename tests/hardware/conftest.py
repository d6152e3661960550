"""Shared helpers of the hardware tests."""

import os

import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
HARDWARE_DIR = os.path.join(REPO, "hardware")
VECTORS = os.path.join(HARDWARE_DIR, "test_vectors.txt")


def load_vectors():
    """Parse hardware/test_vectors.txt into (kind, tokens) tuples."""
    out = []
    with open(VECTORS) as fh:
        for line in fh:
            tokens = line.split()
            if tokens and not tokens[0].startswith("#"):
                out.append((tokens[0], tokens[1:]))
    return out


@pytest.fixture
def vectors():
    return load_vectors()
