"""Experiments on top of the learners: statistics over seeds and equilibrium checks (textbook auctions)."""
