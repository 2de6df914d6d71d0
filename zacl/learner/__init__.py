"""MAPPO: rollout, GAE, value normalisation and the clipped PPO update."""
