"""Physics backends for ``DroneRacingEnv``; found by name through the registry."""
