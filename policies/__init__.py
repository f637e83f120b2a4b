"""Pilots: the scripted baseline, and (later) PPO builders and exporters."""
