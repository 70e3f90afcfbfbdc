"""Imitation learning (paper §3.2): the Proposal and Action networks, their losses, training."""
