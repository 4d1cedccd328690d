# rl-zoo3 hyperparameters of DRACO2 on the registered ids (rl-zoo3's format: one entry per env id).
# Train with: python -m sb3_draco.zoo train --algo draco2 --env sb3_draco/FirstPriceReverse-v0
# Keys other than n_timesteps, policy, n_envs and rl-zoo3's own (normalize, env_wrapper, ...) are DRACO2
# constructor arguments; the view's options go to --env-kwargs (e.g. --env-kwargs history:16).
sb3_draco/FirstPriceReverse-v0: &paper
  n_timesteps: !!float 2e4
  policy: 'DracoPolicy'
  n_envs: 1
  variant: 'dra'

sb3_draco/SecondPriceForward-v0:
  <<: *paper

sb3_draco/TextbookFirstPrice-v0: &textbook
  n_timesteps: !!float 2e4
  policy: 'DracoPolicy'
  n_envs: 1
  variant: 'sht'

sb3_draco/TextbookSecondPrice-v0:
  <<: *textbook
