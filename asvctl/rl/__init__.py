"""Deep reinforcement learning: the tracking environment, the paper's reward, DDPG training, policy export."""

ENV_ID = "asvctl/Tracking-v0"


def register() -> None:
    """Register ``asvctl/Tracking-v0`` with gymnasium (idempotent)."""
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="asvctl.rl.env:TrackingEnv")
