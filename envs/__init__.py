"""The repeated-auction game (``AuctionGame``), its configuration and its gymnasium / VecEnv / PettingZoo views."""
