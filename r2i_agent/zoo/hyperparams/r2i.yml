# R2I's hyperparameters for rl_zoo3, one entry per bundled env id and a default.
# Written by tools/zoo_hyperparams.py (do not edit by hand): the preset our results support
# and the budget learn() uses (r2i_agent/budget.py). Any R2I keyword is a valid entry key:
# a config field (train_ratio, model_lr, batch_length, ...), preset, n_envs, ...
#   python -m r2i_agent.zoo train --algo r2i --env r2i/RepeatPrevious-Easy-v0
r2i/Autoencode-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/Autoencode-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/Autoencode-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/Battleship-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/Battleship-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/Battleship-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/Concentration-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/Concentration-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/Concentration-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/CountRecall-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/CountRecall-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/CountRecall-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/DiscountingChain-1-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/DiscountingChain-10-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/DiscountingChain-100-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/DiscountingChain-3-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/DiscountingChain-30-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/HigherLower-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/HigherLower-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/HigherLower-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/LabyrinthEscape-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/LabyrinthEscape-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/LabyrinthEscape-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/LabyrinthExplore-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/LabyrinthExplore-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/LabyrinthExplore-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/MemoryLength-1-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-10-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000
r2i/MemoryLength-100-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-12-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-14-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-17-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-2-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-20-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-200-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-25-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-3-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-30-v0:
  policy: auto
  preset: cpu
  n_timesteps: 16384
r2i/MemoryLength-4-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-40-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-400-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-5-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-50-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-6-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-60-v0:
  policy: auto
  preset: cpu
  n_timesteps: 16384
r2i/MemoryLength-7-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-70-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-8-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-80-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-9-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-90-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryLength-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemoryMaze-11x11-ExtraObs-v0:
  policy: auto
  preset: medium-memory
  n_timesteps: 400000000
r2i/MemoryMaze-11x11-v0:
  policy: auto
  preset: medium-memory
  n_timesteps: 400000000
r2i/MemoryMaze-13x13-ExtraObs-v0:
  policy: auto
  preset: medium-memory
  n_timesteps: 400000000
r2i/MemoryMaze-13x13-v0:
  policy: auto
  preset: medium-memory
  n_timesteps: 400000000
r2i/MemoryMaze-15x15-ExtraObs-v0:
  policy: auto
  preset: medium-memory
  n_timesteps: 400000000
r2i/MemoryMaze-15x15-v0:
  policy: auto
  preset: medium-memory
  n_timesteps: 400000000
r2i/MemoryMaze-9x9-ExtraObs-v0:
  policy: auto
  preset: medium-memory
  n_timesteps: 400000000
r2i/MemoryMaze-9x9-v0:
  policy: auto
  preset: medium-memory
  n_timesteps: 400000000
r2i/MemorySize-1-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-10-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-12-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-14-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-17-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-2-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-20-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-25-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-3-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-30-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-4-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-40-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-5-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-6-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-7-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-8-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MemorySize-9-v0:
  policy: auto
  preset: cpu
  n_timesteps: 5000000
r2i/MineSweeper-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/MineSweeper-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/MineSweeper-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/MultiarmedBandit-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/MultiarmedBandit-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/MultiarmedBandit-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/NoisyPositionOnlyCartPole-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/NoisyPositionOnlyCartPole-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/NoisyPositionOnlyCartPole-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/PositionOnlyCartPole-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/PositionOnlyCartPole-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/PositionOnlyCartPole-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/RepeatFirst-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/RepeatFirst-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/RepeatFirst-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/RepeatPrevious-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 30000
r2i/RepeatPrevious-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 40960
r2i/RepeatPrevious-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 32768
r2i/VelocityOnlyCartPole-Easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/VelocityOnlyCartPole-Hard-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/VelocityOnlyCartPole-Medium-v0:
  policy: auto
  preset: cpu
  n_timesteps: 10000000
r2i/atari-Alien-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Amidar-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Assault-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Asterix-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-BankHeist-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-BattleZone-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Boxing-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Breakout-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-ChopperCommand-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-CrazyClimber-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-DemonAttack-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Freeway-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Frostbite-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Gopher-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Hero-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Jamesbond-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Kangaroo-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Krull-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-KungFuMaster-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-MsPacman-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Pong-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-PrivateEye-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Qbert-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-RoadRunner-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-Seaquest-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/atari-UpNDown-v0:
  policy: auto
  preset: small
  n_timesteps: 400000
r2i/dmc-cartpole-balance-pixels-v0:
  policy: auto
  preset: small
  n_timesteps: 1000000
r2i/dmc-cartpole-balance-v0:
  policy: auto
  preset: cpu
  n_timesteps: 1000000
r2i/dmc-cartpole-swingup-pixels-v0:
  policy: auto
  preset: small
  n_timesteps: 1000000
r2i/dmc-cartpole-swingup-v0:
  policy: auto
  preset: cpu
  n_timesteps: 1000000
r2i/dmc-cheetah-run-pixels-v0:
  policy: auto
  preset: small
  n_timesteps: 1000000
r2i/dmc-cheetah-run-v0:
  policy: auto
  preset: cpu
  n_timesteps: 1000000
r2i/dmc-finger-spin-pixels-v0:
  policy: auto
  preset: small
  n_timesteps: 1000000
r2i/dmc-finger-spin-v0:
  policy: auto
  preset: cpu
  n_timesteps: 1000000
r2i/dmc-reacher-easy-pixels-v0:
  policy: auto
  preset: small
  n_timesteps: 1000000
r2i/dmc-reacher-easy-v0:
  policy: auto
  preset: cpu
  n_timesteps: 1000000
r2i/dmc-walker-walk-pixels-v0:
  policy: auto
  preset: small
  n_timesteps: 1000000
r2i/dmc-walker-walk-v0:
  policy: auto
  preset: cpu
  n_timesteps: 1000000
default:
  policy: auto
  n_timesteps: 1000000
