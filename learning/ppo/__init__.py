"""The MAPPO core: networks, PPO losses, returns, the rollout buffer, normalisation and the trainer."""
