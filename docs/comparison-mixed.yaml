# The comparison's mixed population: DRACO2 (DRA), PPO, A2C, SAC, TD3 and RecurrentPPO in the same paper FP game.
config: paper_fp
n_games: 16
history: 16
learners:
  - {name: draco2-dra0, algo: draco2-dra, seats: [0]}
  - {name: ppo0, algo: ppo, seats: [1]}
  - {name: a2c0, algo: a2c, seats: [2]}
  - {name: sac0, algo: sac, seats: [3]}
  - {name: td30, algo: td3, seats: [4]}
  - {name: recurrentppo0, algo: recurrentppo, seats: [5]}
