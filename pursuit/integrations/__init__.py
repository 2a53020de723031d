"""The game for code outside TorchRL: `vector.PursuitVecEnv` (numpy arrays, many sub-envs) and,
with the ``pettingzoo`` extra, `pettingzoo.PursuitParallelEnv` (docs/pettingzoo.md)."""
