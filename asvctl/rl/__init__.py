"""Deep reinforcement learning: the tracking environment, the paper's reward, training, policy export.

Importing this package (``import asvctl`` does it) registers ``asvctl/Tracking-v0`` with
gymnasium, so ``gymnasium.make("asvctl/Tracking-v0")`` and
``gymnasium.make("asvctl.rl:asvctl/Tracking-v0")`` both work.
"""

ENV_ID = "asvctl/Tracking-v0"


def register() -> None:
    """Register ``asvctl/Tracking-v0`` with gymnasium (idempotent); nothing happens without gymnasium."""
    try:
        import gymnasium as gym
    except ImportError:  # pragma: no cover - gymnasium is a core dependency
        return
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="asvctl.rl.env:TrackingEnv", max_episode_steps=300)  # 30 s at 10 Hz, the default episode


register()
