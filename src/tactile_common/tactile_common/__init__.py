"""Shared pieces of the TacTip perception graph (see docs/architecture.md)."""
