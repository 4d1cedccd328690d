"""Parts shared by the algorithms and usable on their own with stock SB3 algorithms."""
