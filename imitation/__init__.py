"""Imitation learning with multiple paired inverse/forward models (thesis ch. 4-5)."""
