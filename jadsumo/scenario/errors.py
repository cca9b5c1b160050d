"""The one error type of a bad scenario."""

from __future__ import annotations


class ScenarioError(ValueError):
    """A bad scenario: the message names the field, its value and what is allowed."""
