"""Scenario runner and data logger for the Q-learning mini-robot (see docs/architecture.md)."""
