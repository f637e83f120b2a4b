"""Curriculum callbacks for training."""
