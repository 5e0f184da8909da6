"""Peer RL libraries (rsl_rl, Stable-Baselines3) trained on the registered tasks: docs/peers.md."""
