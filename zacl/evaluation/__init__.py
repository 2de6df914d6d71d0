"""Evaluation: playing policies against random or frozen opponents."""
