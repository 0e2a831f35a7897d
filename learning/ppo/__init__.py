"""The MAPPO core: networks, PPO losses, returns, the rollout buffer, normalization and the trainer."""
