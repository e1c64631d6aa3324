"""Gymnasium environments of the twin (the ``rl`` extra)."""
