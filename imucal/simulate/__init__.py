"""Simulated sensors and mechanisms with known truth: imucal's own ground truth."""
