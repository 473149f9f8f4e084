"""Helpers of the sim tests (the shared ones live in ``tests.helpers``)."""

from tests.helpers import free_port, wait_for

__all__ = ["free_port", "wait_for"]
